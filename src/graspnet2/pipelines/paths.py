"""Location of the packaged Hydra configs (never relative to the working directory)."""

from __future__ import annotations

from pathlib import Path

# conf/ sits at the repository root next to src/; an editable install finds it here.
CONFIG_DIR = Path(__file__).resolve().parents[3] / "conf"
#: The repository root (models/, examples/): ``${paths.root_dir}`` in configs.
ROOT_DIR = CONFIG_DIR.parent


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    # `${repo_root:}` lets configs name shipped files (models/*.ckpt) wherever one launches from
    OmegaConf.register_new_resolver("repo_root", lambda: str(ROOT_DIR), replace=True)


_register_resolvers()
