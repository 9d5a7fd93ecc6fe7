"""Location of the packaged Hydra configs (never relative to the working directory)."""

from __future__ import annotations

from pathlib import Path

# conf/ sits at the repository root next to src/; an editable install finds it here.
CONFIG_DIR = Path(__file__).resolve().parents[3] / "conf"
#: The repository root (models/, examples/): ``${paths.root_dir}`` in configs.
ROOT_DIR = CONFIG_DIR.parent
#: Where a training run keeps the checkpoint that ``ckpt_path=last`` resumes from.
LAST_CHECKPOINT = Path("checkpoints") / "last.ckpt"


def newest_last_checkpoint(runs_dir: str | Path) -> Path | None:
    """The most recently written ``<run>/checkpoints/last.ckpt`` under ``runs_dir``, or None."""
    found = [p for p in Path(runs_dir).glob(f"*/{LAST_CHECKPOINT.as_posix()}") if p.is_file()]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def training_run_dir(runs_dir: str, ckpt_path: str | None, stamp: str) -> str:
    """The folder of a training run: ``runs_dir/stamp``, or with ``ckpt_path=last`` the folder
    of the run it resumes, so that its checkpoints, top-k history, metrics and log continue in
    one place (``${training_run_dir:...}`` in conf/train.yaml's hydra.run.dir).
    """
    if ckpt_path == "last":
        last = newest_last_checkpoint(runs_dir)
        if last is not None:
            return str(last.parents[len(LAST_CHECKPOINT.parts) - 1])
    return str(Path(runs_dir) / stamp)


def hydra_output_subdir(ckpt_path: str | None, stamp: str) -> str:
    """``.hydra`` of a new run; ``.hydra/resumed-<stamp>`` for each ``ckpt_path=last`` resume,
    so that the first run's composed config and overrides are kept beside the resumes'.
    """
    return f".hydra/resumed-{stamp}" if ckpt_path == "last" else ".hydra"


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    # `${repo_root:}` lets configs name shipped files (models/*.ckpt) wherever one launches from
    OmegaConf.register_new_resolver("repo_root", lambda: str(ROOT_DIR), replace=True)
    OmegaConf.register_new_resolver("training_run_dir", training_run_dir, replace=True)
    OmegaConf.register_new_resolver("hydra_output_subdir", hydra_output_subdir, replace=True)


_register_resolvers()
