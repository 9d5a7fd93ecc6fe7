"""Grasp planners from config: ``grasp_planner`` nodes (conf/grasp_planner/*.yaml) to callables.

Each node names the class (or classmethod) that builds its planner with ``_target_`` and
``_partial_: true``: evaluation runs rounds in worker processes, so :func:`planner_factory`
returns a picklable zero-argument ``functools.partial`` that builds the planner in each worker.
A new planner is one class plus one YAML file. The shipped ones: the end-to-end network
(:meth:`graspnet2.eval.NetworkPlanner.from_checkpoint`), ``highest_point`` (a top-down sanity
baseline), the sampling baselines, and ``label_oracle`` (PRIVILEGED: Algorithm 1's label
grasps on the simulator's true scene, the ceiling of learning from the labels;
:mod:`graspnet2.eval.oracle`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any

from graspnet2.eval.grasp_planner import GraspPlanner
from graspnet2.exceptions import Graspnet2Error
from graspnet2.pipelines.config import ConfigError, instantiate_node, to_container
from graspnet2.pipelines.renamed_keys import check_kind_node, check_renamed_keys

log = logging.getLogger(__name__)


def planner_factory(node: Any) -> Callable[[], GraspPlanner]:
    """A picklable zero-argument callable that builds the planner (in a worker process).

    Raises:
        ConfigError: an old ``kind:`` node, an unknown key or a value of the wrong type.
    """
    values = dict(to_container(node) or {})
    check_kind_node(values, "grasp_planner")
    check_renamed_keys({"grasp_planner": values})  # a user config's old label_planner node
    given = {}
    if "predictor" in values:  # the network's GraspPredictor.from_checkpoint settings
        from graspnet2.pipelines.predict import predictor_overrides

        given["predictor"] = predictor_overrides(values["predictor"], "grasp_planner.predictor")
    make = instantiate_node({**values, "_partial_": True}, "grasp_planner", given)
    return functools.partial(_build, make, str(values["_target_"]))


def _build(make: Callable[[], GraspPlanner], target: str) -> GraspPlanner:
    try:
        return make()
    except (TypeError, Graspnet2Error) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"grasp_planner ({target}): {exc}") from exc


def build_planner(node: Any) -> GraspPlanner:
    """The planner of a ``grasp_planner`` node or dict, built now (:func:`planner_factory`).

    Raises:
        ConfigError: an old ``kind:`` node, an unknown key, a missing checkpoint.
    """
    return planner_factory(node)()


def planner_name(node: Any) -> str:
    """The name in reports: the node's ``name``, else its target's last name."""
    values = to_container(node) or {}
    target = str(values.get("_target_") or values.get("kind") or "planner")
    return str(values.get("name") or target.removesuffix(".from_checkpoint").rsplit(".", 1)[-1])


#: The label oracle's target (``kind: label_oracle`` in records of runs from before _target_).
ORACLE_TARGET = "graspnet2.eval.oracle.LabelOraclePlanner.from_settings"


def is_label_oracle(node: Any) -> bool:
    """Whether a ``grasp_planner`` node (or one recorded in a run's planner.json) is the label
    oracle's.
    """
    values = to_container(node) or {}
    return values.get("_target_") == ORACLE_TARGET or values.get("kind") == "label_oracle"


def composed_planner_node(name: str, overrides: tuple[str, ...] | list[str] = ()) -> dict:
    """conf/grasp_planner/NAME.yaml as ``python evaluate.py grasp_planner=NAME OVERRIDES...``
    composes it (its predictor settings and the checkpoint's calibrated threshold), resolved
    to a plain dict: how bench/clutter.py and scripts/agreement_study.py get their planners.

    Raises:
        hydra's errors for an unknown planner or override.
    """
    from hydra import compose, initialize_config_dir

    from graspnet2.pipelines import predictor_node  # noqa: F401 (registers the predictor group)
    from graspnet2.pipelines.paths import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", [f"grasp_planner={name}", *overrides])
    return dict(to_container(cfg.grasp_planner))
