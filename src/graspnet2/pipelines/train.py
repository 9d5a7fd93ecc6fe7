"""Training pipeline: ``run(cfg)`` instantiates data, network, LightningModule, trainer; fits.

Returns the trainer's final metrics (a sweep optimises ``cfg.optimized_metric``). Writes the
resolved config next to the checkpoints. When the dataset is missing and
``generate_if_missing.enabled``, it is generated first by the data-generation app.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from graspnet2.data.shards import list_shards
from graspnet2.pipelines.config import ConfigError, to_container, to_dataclass
from graspnet2.pipelines.paths import CONFIG_DIR

log = logging.getLogger(__name__)


def ensure_dataset(cfg: DictConfig) -> Path:
    """The dataset root; generated with the data-generation app when empty and allowed."""
    root = Path(cfg.data.config.root)
    if list_shards(root) if root.is_dir() else []:
        return root
    gen = cfg.generate_if_missing
    if not gen.enabled:
        raise ConfigError(
            f"no scene shards in {root}: generate them with `python datagen/generate.py "
            "stage=scenes ...` or set generate_if_missing.enabled=true"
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
        subprocess.run(cmd, check=True)
    return root


def resolve_ckpt(cfg: DictConfig) -> str | None:
    """``ckpt_path``: None, a path, or "last" (the newest last.ckpt of this run_name)."""
    if cfg.ckpt_path in (None, "", "null"):
        return None
    if cfg.ckpt_path == "last":
        runs = Path(cfg.paths.output_dir) / cfg.run_name / "runs"
        found = sorted(runs.glob("*/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime)
        if not found:
            raise ConfigError(f"ckpt_path=last but no last.ckpt under {runs}")
        return str(found[-1])
    path = Path(cfg.ckpt_path)
    if not path.is_file():
        raise ConfigError(f"ckpt_path {path} does not exist")
    return str(path)


def build_module(cfg: DictConfig):
    """The network and the LightningModule from the model / lit groups.

    A ``lit`` node with a ``_target_`` (e.g. conf/lit/candidates.yaml, the sampling baselines)
    is instantiated with ``net`` = the instantiated ``model`` node; otherwise the GraspNet
    and GraspLitModule are built from plain values.
    """
    if "_target_" in cfg.lit:
        return instantiate(cfg.lit, net=instantiate(cfg.model, _convert_="all"), _convert_="all")
    from graspnet2.lit import GraspLitModule, LossConfig, OptimizerConfig, SchedulerConfig
    from graspnet2.nn import GraspNet, GraspNetConfig

    model_cfg = to_container(cfg.model)
    net = GraspNet(GraspNetConfig.from_dict(model_cfg))
    lit_cfg = dict(to_container(cfg.lit))
    loss = to_dataclass(LossConfig, lit_cfg.pop("loss", {}), "lit.loss")
    optimizer = to_dataclass(OptimizerConfig, lit_cfg.pop("optimizer", {}), "lit.optimizer")
    scheduler = lit_cfg.pop("scheduler", None)
    if scheduler is not None:
        scheduler = to_dataclass(SchedulerConfig, scheduler, "lit.scheduler")
    return GraspLitModule(
        net=net,
        loss=loss,
        optimizer=optimizer,
        scheduler=scheduler,
        net_config=model_cfg,
        **lit_cfg,
    )


def neighbourhood_plan(cfg: DictConfig, module: Any) -> Any:
    """The network's neighbourhood plan when ``precompute_neighbourhoods`` (else None): the
    DataLoader workers then compute FPS / ball query / 3-NN of every sample (docs/training.md)."""
    if not cfg.get("precompute_neighbourhoods", False):
        return None
    return getattr(getattr(module, "net", None), "neighbourhood_plan", None)


def apply_runtime_config(cfg: DictConfig) -> None:
    """Threads, allocator and training path of this process (``cfg.runtime``)."""
    from graspnet2.runtime import RuntimeConfig, apply_runtime

    apply_runtime(to_dataclass(RuntimeConfig, cfg.get("runtime") or {}, "runtime"))


def run(cfg: DictConfig) -> dict[str, float]:
    L.seed_everything(int(cfg.seed), workers=True)
    apply_runtime_config(cfg)
    ensure_dataset(cfg)
    module = build_module(cfg)
    # a partial, then the plan: instantiate() would turn the plan into a config node
    datamodule = instantiate(cfg.data, _partial_=True)(
        neighbourhoods=neighbourhood_plan(cfg, module)
    )
    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c]
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c]
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    trainer.fit(module, datamodule=datamodule, ckpt_path=resolve_ckpt(cfg))
    metrics: dict[str, Any] = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.test and list_shards(Path(cfg.data.config.root), "test"):
        tested = trainer.test(
            module,
            datamodule=datamodule,
            ckpt_path="best"
            if trainer.checkpoint_callback and trainer.checkpoint_callback.best_model_path
            else None,
        )
        for row in tested:
            metrics.update({k: float(v) for k, v in row.items()})
    log.info(
        "run directory: %s; metrics: %s", run_dir, {k: round(v, 4) for k, v in metrics.items()}
    )
    return metrics
