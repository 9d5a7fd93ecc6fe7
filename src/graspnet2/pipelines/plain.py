"""Training from a resolved config file, without Hydra (machines that lack it, e.g. lent GPUs).

``python train.py ... --cfg job --resolve`` prints the composed training config with every
interpolation resolved; conf/resolved/ holds such files (a test keeps them equal to what Hydra
composes). :func:`run_resolved` trains from one exactly as ``pipelines.train.run`` would, with
a small ``_target_`` instantiation of its own: it needs only torch, lightning, numpy, scipy and
pyyaml. ``scripts/train_resolved.py`` is its command line.
"""

from __future__ import annotations

import copy
import importlib
import logging
from pathlib import Path
from typing import Any

import yaml

from graspnet2.pipelines.config import ConfigError, to_dataclass, typed_arguments

log = logging.getLogger(__name__)


def load_resolved(path: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """A resolved config file with ``key.sub=value`` overrides (values parsed as YAML).

    Raises:
        ConfigError: on an unresolved interpolation left in the file or a malformed override.
    """
    cfg = yaml.safe_load(Path(path).read_text())
    if not isinstance(cfg, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    cfg.pop("hydra", None)
    old_run_dir = cfg.get("run_dir")
    for item in overrides or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r} is not key=value")
        node = cfg
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part} is not a mapping")
        node[leaf] = yaml.safe_load(raw) if raw else None
    if old_run_dir and cfg.get("run_dir") != old_run_dir:
        # every path that was resolved from run_dir (checkpoints, logs) moves with it
        new_run_dir = str(cfg["run_dir"])
        cfg = _retarget(cfg, str(old_run_dir), new_run_dir)
    _check_resolved(cfg, "")
    return cfg


def _retarget(node: Any, old: str, new: str) -> Any:
    if isinstance(node, dict):
        return {k: _retarget(v, old, new) for k, v in node.items()}
    if isinstance(node, list):
        return [_retarget(v, old, new) for v in node]
    if isinstance(node, str) and (node == old or node.startswith(old + "/")):
        return new + node[len(old) :]
    return node


def _check_resolved(node: Any, where: str) -> None:
    if isinstance(node, dict):
        for k, v in node.items():
            _check_resolved(v, f"{where}.{k}" if where else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_resolved(v, f"{where}[{i}]")
    elif isinstance(node, str) and "${" in node:
        raise ConfigError(
            f"{where}: unresolved interpolation {node!r}; write the file with --resolve"
        )


def instantiate(node: Any, **kwargs: Any) -> Any:
    """Hydra's ``instantiate`` for plain resolved values: ``_target_`` nodes (and ``_partial_``)
    become objects, recursively; anything else is returned as it is.
    """
    if isinstance(node, list):
        return [instantiate(v) for v in node]
    if not isinstance(node, dict):
        return node
    if "_target_" not in node:
        return {k: instantiate(v) for k, v in node.items()}
    node = dict(node)
    target = node.pop("_target_")
    partial = node.pop("_partial_", False)
    node.pop("_convert_", None)
    fn = _import(target)
    args = {k: instantiate(v) for k, v in node.items()} | kwargs
    if partial:
        import functools

        return functools.partial(fn, **args)
    return fn(**args)


def build_module(cfg: dict[str, Any]) -> Any:
    """The network and its LightningModule from the ``model`` and ``lit`` values (both
    ``_target_`` nodes, as for pipelines.train.build_module).
    """
    model = copy.deepcopy(cfg["model"])
    lit = dict(copy.deepcopy(cfg["lit"]))
    check_targets(model, lit, "regenerate a resolved file with the command in its header")
    net = instantiate(model)
    target = _import(lit["_target_"])
    typed = typed_arguments(target, lit, "lit", lit_arguments(target, net, model))
    return instantiate({k: v for k, v in lit.items() if k not in typed}, **typed)


#: The builders of the training groups' nodes before they named them (what to write).
_GROUP_TARGETS = {"model": "graspnet2.nn.GraspNet.from_spec", "lit": "graspnet2.lit.GraspLitModule"}


def check_targets(model: Any, lit: Any, fix: str = "") -> None:
    """ConfigError for a ``model`` or ``lit`` node without ``_target_`` (a config file from
    before these nodes named their class), naming the ``_target_`` to add.
    """
    for node, where in ((model, "model"), (lit, "lit")):
        if not isinstance(node, dict) or "_target_" not in node:
            raise ConfigError(
                f"{where} has no _target_ (a config from before model and lit nodes named their "
                f"class): add '_target_: {_GROUP_TARGETS[where]}' to it"
                + (f", or {fix}" if fix else "")
            )


def lit_arguments(target: Any, net: Any, model: dict[str, Any]) -> dict[str, Any]:
    """What a pipeline gives the ``lit`` node's class: ``net``, and ``net_config`` (the model
    node's values without ``_target_``: what a checkpoint rebuilds the network from) where
    ``target`` takes one.
    """
    import inspect

    given: dict[str, Any] = {"net": net}
    if target is not None and "net_config" in inspect.signature(target).parameters:
        given["net_config"] = {k: v for k, v in model.items() if not k.startswith("_")}
    return given


def _import(target: str) -> Any:
    module, _, name = target.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):  # a classmethod: Class.method
        owner, _, cls_name = module.rpartition(".")
        return getattr(getattr(importlib.import_module(owner), cls_name), name)


def _callbacks(cfg: dict[str, Any]) -> list[Any]:
    out = []
    for name, node in (cfg.get("callbacks") or {}).items():
        if not node:
            continue
        try:
            out.append(instantiate(node))
        except ImportError as exc:  # e.g. rerun-sdk missing: train without that callback
            log.warning("callback %s left out: %s", name, exc)
    return out


def run_resolved(cfg: dict[str, Any]) -> dict[str, float]:
    """Fit (and test) like ``pipelines.train.run``, from a resolved config dict.

    Generating a missing dataset needs the data-generation app (Hydra, pybullet): here the
    dataset must exist.
    """
    import lightning as L

    from graspnet2.data.shard_names import list_shards
    from graspnet2.pipelines.weights import attach_distill_teacher
    from graspnet2.runtime import RuntimeConfig, apply_runtime

    L.seed_everything(int(cfg.get("seed", 0)), workers=True)
    apply_runtime(to_dataclass(RuntimeConfig, cfg.get("runtime") or {}, "runtime"))
    root = Path(cfg["data"]["config"]["root"])
    if not (root.is_dir() and list_shards(root)):
        raise ConfigError(f"no scene shards in {root}: set data.config.root=DIR")
    module = build_module(cfg)
    attach_distill_teacher(module)  # as train.py does: the teacher of lit.distill, if any
    plan = module.net.neighbourhood_plan if cfg.get("precompute_neighbourhoods") else None
    datamodule = instantiate(cfg["data"], neighbourhoods=plan)
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c]
    trainer = instantiate(cfg["trainer"], callbacks=_callbacks(cfg), logger=loggers or False)
    run_dir = Path(cfg["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.get("test") and list_shards(root, "test"):
        best = trainer.checkpoint_callback and trainer.checkpoint_callback.best_model_path
        for row in trainer.test(module, datamodule=datamodule, ckpt_path="best" if best else None):
            metrics.update({k: float(v) for k, v in row.items()})
    log.info("run directory: %s; metrics: %s", run_dir, metrics)
    return metrics
