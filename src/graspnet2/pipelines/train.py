"""Training pipeline: ``run(cfg)`` instantiates data, network, LightningModule, trainer; fits.

Returns the trainer's final metrics (a sweep optimises ``cfg.optimized_metric``). Writes the
resolved config next to the checkpoints. When the dataset is missing and
``generate_if_missing.enabled``, it is generated first by the data-generation app.
"""

from __future__ import annotations

import difflib
import logging
import subprocess
import sys
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf

from graspnet2.atomic import atomic_write_text
from graspnet2.data.shard_names import list_shards
from graspnet2.pipelines.config import (
    ConfigError,
    check_accelerator,
    instantiate_node,
    to_container,
    to_dataclass,
    validate_config,
)
from graspnet2.pipelines.paths import CONFIG_DIR, LAST_CHECKPOINT, newest_last_checkpoint
from graspnet2.pipelines.plain import check_targets, lit_arguments
from graspnet2.pipelines.weights import attach_distill_teacher, load_net_weights
from graspnet2.workers import stop_on_signals

log = logging.getLogger(__name__)


def ensure_dataset(cfg: DictConfig) -> Path:
    """The dataset root; generated with the data-generation app when empty and allowed.

    Generation only ever fills ``generate_if_missing.dataset_dir``: a ``data.config.root``
    elsewhere without shards is a mistyped or moved dataset, and an error names it (with the
    datasets whose names are close), rather than a new dataset silently made at that path.

    Raises:
        ConfigError: no shards in ``data.config.root`` (or an extra root) and generation is off
            or not meant for that directory.
    """
    root = Path(cfg.data.config.root)
    for extra in cfg.data.config.get("extra_roots") or []:
        if not _has_shards(Path(extra)):
            raise ConfigError(
                f"data.config.extra_roots: no scene shards in {extra}"
                f"{_did_you_mean(Path(extra), cfg)} (extra roots are never generated)"
            )
    if _has_shards(root):
        return root
    gen = cfg.generate_if_missing
    target = gen.get("dataset_dir")
    if not gen.enabled or target is None or Path(target).resolve() != root.resolve():
        why = (
            "generate_if_missing.enabled=false"
            if not gen.enabled
            else f"generate_if_missing only generates generate_if_missing.dataset_dir={target}"
        )
        raise ConfigError(
            f"data.config.root: no scene shards in {root}{_did_you_mean(root, cfg)}. "
            f"Generate them with `python datagen/generate.py stage=scenes dataset_dir={root} "
            f"...`, or point data.config.root at an existing dataset ({why}; to generate this "
            f"one on the fly set generate_if_missing.dataset_dir={root})"
        )
    script = CONFIG_DIR.parent / "datagen" / "generate.py"
    common = [
        f"paths.output_dir={cfg.paths.output_dir}",
        f"run_name={gen.run_name}",
        f"dataset_dir={root}",
    ]
    common += list(gen.overrides)
    for stage in ("objects", "scenes"):
        cmd = [sys.executable, str(script), f"stage={stage}", *common]
        if stage == "objects":
            cmd = [c for c in cmd if not c.startswith(("num_scenes=", "dataset_dir="))]
        log.info("dataset missing: %s", " ".join(cmd[1:]))
        # a SIGTERM to training stops the generator too (subprocess.run kills its child on
        # the exception; the generator's own workers die with it)
        with stop_on_signals():
            subprocess.run(cmd, check=True)
    return root


def _has_shards(root: Path) -> bool:
    return root.is_dir() and bool(list_shards(root))


def _did_you_mean(root: Path, cfg: DictConfig) -> str:
    """`` (did you mean ...?)`` listing existing datasets whose paths are close to ``root``."""
    candidates: set[Path] = set()
    output_dir = Path(cfg.paths.output_dir)
    if output_dir.is_dir():
        candidates.update(p.parent for p in output_dir.glob("*/dataset/dataset.json"))
        candidates.update(p.parent for p in output_dir.glob("*/dataset.json"))
    for folder in (root.parent, root.parent.parent):
        if folder.is_dir():
            candidates.update(p for p in folder.iterdir() if p.is_dir() and _has_shards(p))
    names = {str(p): p for p in candidates if p != root}
    close = difflib.get_close_matches(str(root), list(names), n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(close)}?)" if close else ""


def resolve_ckpt(cfg: DictConfig) -> str | None:
    """``ckpt_path``: None, a path, or "last" (the newest last.ckpt of this run_name).

    Raises:
        ConfigError: the path does not exist, or ``last`` finds no checkpoint (saying whether
            there is no such run or its runs never finished an epoch).
    """
    if cfg.ckpt_path in (None, "", "null"):
        return None
    if cfg.ckpt_path == "last":
        runs = Path(cfg.paths.output_dir) / cfg.run_name / "runs"
        found = newest_last_checkpoint(runs)
        if found is not None:
            return str(found)
        if runs.is_dir() and any(runs.iterdir()):
            raise ConfigError(
                f"ckpt_path=last: the runs in {runs} have not saved a checkpoint yet (each run "
                "writes checkpoints/last.ckpt at the end of every epoch; one stopped during its "
                "first epoch has none): run without ckpt_path to start afresh"
            )
        others = sorted(
            p.parents[3].name
            for p in Path(cfg.paths.output_dir).glob(f"*/runs/*/{LAST_CHECKPOINT.as_posix()}")
        )
        raise ConfigError(
            f"ckpt_path=last: no training run named run_name={cfg.run_name} in "
            f"{cfg.paths.output_dir} ({runs} does not exist); run names with a checkpoint: "
            f"{sorted(set(others)) or 'none'}"
        )
    path = Path(cfg.ckpt_path)
    if not path.is_file():
        raise ConfigError(f"ckpt_path: {path} does not exist")
    from graspnet2.inference.checkpoint import check_checkpoint_format

    check_checkpoint_format(path)  # a text file or an .npz is named, not unpickled
    return str(path)


def _in_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def build_module(cfg: DictConfig) -> Any:
    """The network and the LightningModule from the model / lit groups: both nodes name their
    class with ``_target_`` (conf/model/*.yaml, conf/lit/*.yaml); the ``lit`` node is built
    with ``net`` = the ``model`` node's network and, where its class takes one, ``net_config`` =
    the model node's values (what a checkpoint rebuilds the network from).
    """
    return module_from_nodes(to_container(cfg.model), to_container(cfg.lit))


def module_from_nodes(model: dict[str, Any], lit: dict[str, Any]) -> Any:
    """:func:`build_module` from the plain ``model`` and ``lit`` values (also pipelines/plain.py).

    Raises:
        ConfigError: a node without ``_target_``, an unknown key or a value of the wrong type.
    """
    from hydra.utils import get_object

    check_targets(model, lit)
    net = instantiate_node(model, "model")
    target = get_object(str(lit.get("_target_"))) if lit.get("_target_") else None
    return instantiate_node(lit, "lit", lit_arguments(target, net, model))


def neighbourhood_plan(cfg: DictConfig, module: Any) -> Any:
    """The network's neighbourhood plan when ``precompute_neighbourhoods`` (else None): the
    DataLoader workers then compute FPS / ball query / 3-NN of every sample (docs/training.md).
    """
    if not cfg.get("precompute_neighbourhoods", False):
        return None
    return getattr(getattr(module, "net", None), "neighbourhood_plan", None)


def load_initial_weights(module: Any, path: str | Path) -> None:
    """Start ``module``'s network from the weights of ``path`` (``init_weights``): a train.py
    checkpoint or a release export. Fine-tuning: the optimiser, schedule and step start afresh,
    where ``ckpt_path`` resumes every state of a run.

    Raises:
        ConfigError: an unreadable file, or one whose network is not this run's (the keys or
            shapes that differ are named).
    """
    count = load_net_weights(module.net, path, "init_weights")
    log.info("init_weights: the network starts from %s (%d tensors)", path, count)


def apply_runtime_config(cfg: DictConfig) -> None:
    """Threads, allocator and training path of this process (``cfg.runtime``)."""
    from graspnet2.runtime import RuntimeConfig, apply_runtime

    apply_runtime(to_dataclass(RuntimeConfig, cfg.get("runtime") or {}, "runtime"))


def run(cfg: DictConfig) -> dict[str, float]:
    """Fit (and test) the model of ``cfg``; returns the trainer's final metrics.

    With ``ckpt_path=last`` the run continues in the folder of the run it resumes (its
    checkpoints, top-k history, CSV metrics and .rrd files), whatever ``run_dir`` says.
    """
    validate_config(cfg)
    check_accelerator(cfg.get("trainer"))
    L.seed_everything(int(cfg.seed), workers=True)
    apply_runtime_config(cfg)
    ckpt_path = resolve_ckpt(cfg)
    if ckpt_path is not None and cfg.ckpt_path == "last":
        resumed = Path(ckpt_path).parents[len(LAST_CHECKPOINT.parts) - 1]
        if _in_multirun():
            # the jobs of a sweep would all write into that one folder: each keeps its own
            log.warning("ckpt_path=last in a multirun: %s starts from %s", cfg.run_dir, ckpt_path)
        elif resumed.resolve() != Path(cfg.run_dir).resolve():
            cfg.run_dir = str(resumed)
        log.info("ckpt_path=last: continuing %s from %s", resumed, ckpt_path)
    ensure_dataset(cfg)
    module = build_module(cfg)
    if cfg.get("init_weights"):
        if ckpt_path is not None:
            raise ConfigError("init_weights starts a new run from weights; ckpt_path resumes one")
        load_initial_weights(module, cfg.init_weights)
    attach_distill_teacher(module)
    # a partial, then the plan: instantiate() would turn the plan into a config node
    plan = neighbourhood_plan(cfg, module)
    # only the scene datamodule takes a plan; the baselines' candidate classifiers have none
    datamodule = instantiate(cfg.data, _partial_=True)(
        **({} if plan is None else {"neighbourhoods": plan})
    )
    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c]
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c]
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics: dict[str, Any] = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.test and list_shards(Path(cfg.data.config.root), "test"):
        # the best by the grasp metric (the first ModelCheckpoint; last.ckpt is the second)
        first = trainer.checkpoint_callback
        best = first.best_model_path if isinstance(first, ModelCheckpoint) else ""
        tested = trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
        for row in tested:
            metrics.update({k: float(v) for k, v in row.items()})
    log.info(
        "run directory: %s; metrics: %s", run_dir, {k: round(v, 4) for k, v in metrics.items()}
    )
    return metrics
