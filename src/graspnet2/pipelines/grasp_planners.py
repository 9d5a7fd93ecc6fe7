"""Grasp planners from config: ``grasp_planner`` nodes (conf/grasp_planner/*.yaml) to callables.

Evaluation runs rounds in worker processes, so a planner is described by a plain dict and
built inside each worker (:func:`planner_factory` returns a picklable zero-argument callable).
Kinds: ``network`` (the end-to-end model, :class:`graspnet2.eval.NetworkPlanner`),
``highest_point`` (a top-down sanity baseline), the sampling baselines, and ``label_oracle``
(PRIVILEGED: Algorithm 1's label grasps on the simulator's true scene, the ceiling of learning
from the labels; :mod:`graspnet2.eval.oracle`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graspnet2.baselines import BASELINE_KINDS
from graspnet2.eval.grasp_planner import GraspPlanner, NetworkPlanner
from graspnet2.pipelines.config import ConfigError, to_container, to_dataclass
from graspnet2.pipelines.renamed_keys import check_renamed_keys

log = logging.getLogger(__name__)


def _network(values: dict[str, Any]) -> GraspPlanner:
    from graspnet2.inference.predictor import GraspPredictor
    from graspnet2.pipelines.predict import predictor_overrides

    checkpoint = values.pop("checkpoint", None)
    if not checkpoint:
        raise ConfigError("grasp_planner.checkpoint= is required for kind=network")
    if not Path(checkpoint).is_file():
        raise ConfigError(f"grasp_planner.checkpoint: no file {checkpoint}")
    name = values.pop("name", "graspnet2")
    trusted = bool(values.pop("trust_checkpoint", False))
    predictor = GraspPredictor.from_checkpoint(
        checkpoint,
        trusted=trusted,
        **predictor_overrides(values.pop("predictor", None), "grasp_planner.predictor"),
    )
    if values:
        raise ConfigError(
            f"grasp_planner (kind=network): unknown key(s) {sorted(values)}; valid: checkpoint, "
            "name, trust_checkpoint, predictor, torch_threads"
        )
    return NetworkPlanner(predictor, name=name)


def _highest_point(values: dict[str, Any]) -> GraspPlanner:
    from graspnet2.baselines.highest_point import HighestPointPlanner

    name = values.pop("name", None)
    try:
        planner = HighestPointPlanner(**values)
    except TypeError as exc:
        raise ConfigError(f"grasp_planner (kind=highest_point): {exc}") from exc
    values.clear()
    if name:
        planner.name = name
    return planner


def _baseline(kind: str) -> Callable[[dict[str, Any]], GraspPlanner]:
    def build(values: dict[str, Any]) -> GraspPlanner:
        from graspnet2.baselines.planners import load_baseline, planner_from_checkpoint

        checkpoint = values.pop("checkpoint", None)
        if not checkpoint or not Path(checkpoint).is_file():
            raise ConfigError(
                f"grasp_planner.checkpoint: no {kind} checkpoint at {checkpoint}; train one with "
                f"`python train.py +experiment=baseline_{kind}` (docs/baselines.md)"
            )
        _, spec = load_baseline(checkpoint)
        if spec["net_kind"] != kind:
            raise ConfigError(
                f"grasp_planner.checkpoint {checkpoint} is a {spec['net_kind']} model, not {kind}"
            )
        try:
            return planner_from_checkpoint(checkpoint, **values)
        except TypeError as exc:
            raise ConfigError(f"grasp_planner (kind={kind}): {exc}") from exc
        finally:
            values.clear()

    return build


def _label_oracle(values: dict[str, Any]) -> GraspPlanner:
    from graspnet2.eval.errors import EvaluationError
    from graspnet2.eval.oracle import LabelOraclePlanner
    from graspnet2.geometry.gripper import GripperSpec
    from graspnet2.labelling.scene_grasps import SceneGraspConfig
    from graspnet2.labelling.single_object import LabellingConfig

    where = "grasp_planner (kind=label_oracle)"
    check_renamed_keys({"grasp_planner": values})  # a user config's old label_planner node
    for key in ("gripper", "labelling"):
        if not isinstance(values.get(key), dict):
            raise ConfigError(f"{where}: {key} must be a mapping, got {values.get(key)!r}")
    gripper = to_dataclass(GripperSpec, values.pop("gripper"), "grasp_planner.gripper")
    labelling = to_dataclass(LabellingConfig, values.pop("labelling"), "grasp_planner.labelling")
    scene = to_dataclass(
        SceneGraspConfig, values.pop("scene_grasps", None) or {}, "grasp_planner.scene_grasps"
    )
    cache_dir = values.pop("cache_dir", None)
    seed = int(values.pop("seed", 0))
    name = str(values.pop("name", "label_oracle"))
    skip_failed = bool(values.pop("skip_failed", True))
    order = str(values.pop("supplementary_order", "score"))
    if values:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(values)}; valid: name, gripper, labelling, "
            "scene_grasps, cache_dir, seed, skip_failed, supplementary_order"
        )
    try:
        planner = LabelOraclePlanner(
            gripper,
            labelling,
            scene,
            cache_dir,
            seed=seed,
            name=name,
            skip_failed=skip_failed,
            supplementary_order=order,
        )
    except EvaluationError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    log.info("%r", planner)
    return planner


#: kind -> builder of a planner from the node's other values (which it consumes).
PLANNER_KINDS: dict[str, Callable[[dict[str, Any]], GraspPlanner]] = {
    "network": _network,
    "highest_point": _highest_point,
    **{kind: _baseline(kind) for kind in BASELINE_KINDS},
    "label_oracle": _label_oracle,
}


def build_planner(node: Any) -> GraspPlanner:
    """A planner from a ``grasp_planner`` node or dict (``kind`` plus that kind's values).

    Raises:
        ConfigError: unknown kind or key, a missing checkpoint.
    """
    values = dict(to_container(node) or {})
    kind = values.pop("kind", None)
    if kind not in PLANNER_KINDS:
        raise ConfigError(
            f"grasp_planner.kind must be one of {sorted(PLANNER_KINDS)}, got {kind!r}"
        )
    threads = values.pop("torch_threads", None)
    if threads:
        import torch

        torch.set_num_threads(int(threads))
    return PLANNER_KINDS[kind](values)


def planner_factory(node: Any) -> Callable[[], GraspPlanner]:
    """A picklable zero-argument callable that builds the planner (in a worker process)."""
    return functools.partial(build_planner, to_container(node))
