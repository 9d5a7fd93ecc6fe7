"""Evaluation pipeline: ``run(cfg)`` measures one planner by RAHP and simulated clutter removal.

* ``rahp`` (paper VI.A): recall at high precision on labelled views (``evaluate_rahp``);
  ``calibration.json`` holds the category thresholds that reach each precision target.
* ``clutter`` (paper VI.B, Table I; VGN/GIGA): rounds of the chosen protocol on the known and
  the novel object sets, in parallel over cores, one JSON per round (resume), then
  ``clutter.json``, ``clutter.png``.

Both end in ``report.md`` (the tables) and ``report.json`` (everything), and return the flat
metrics (``rahp``, ``clutter/known/success_rate``, ...) for Hydra sweeps.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import DictConfig

from graspnet2.atomic import atomic_write_json, ensure_writable_dir
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import needs_scene_state
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects.mesh import ObjectMesh
from graspnet2.objects.sets import ObjectSetConfig, load_valid_objects
from graspnet2.pipelines import predictor_node  # noqa: F401 (the predictor config group)
from graspnet2.pipelines.config import (
    ConfigError,
    instantiate_node,
    to_container,
    to_dataclass,
    validate_config,
)
from graspnet2.pipelines.evaluate_rahp import rahp_planner_node, run_rahp
from graspnet2.pipelines.evaluate_report import finite_or_none, markdown_report
from graspnet2.pipelines.grasp_planners import (
    build_planner,
    is_label_oracle,
    planner_factory,
    planner_name,
)
from graspnet2.pipelines.object_sets import object_settings
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.renamed_keys import targets_for_kinds
from graspnet2.vis.plots import plot_clutter
from graspnet2.workers import worker_count

if TYPE_CHECKING:
    from graspnet2.eval.clutter import ClutterProtocol

log = logging.getLogger(__name__)

TASKS = ("rahp", "clutter")
CLUTTER_SETS = ("known", "novel")


# ------------------------------------------------------------------------------ object pools
def min_extent_m(obj: ObjectMesh) -> float:
    """Smallest side of the object's oriented bounding box, metres."""
    return float(np.min(obj.mesh.bounding_box_oriented.primitive.extents))


def load_clutter_objects(
    settings: list[ObjectSetConfig], max_min_extent_m: float | None = None
) -> list[ObjectMesh]:
    """The valid objects of every object set in ``settings``, optionally only those whose
    smallest bounding-box side is below ``max_min_extent_m`` (the gripper can close on them at
    all). Picklable with ``functools.partial`` (built in each worker).

    Raises:
        ConfigError: an object set is empty after validation and the filter.
    """
    pool: list[ObjectMesh] = []
    for setting in settings:
        object_set = setting.object_set()
        objects, rejects = load_valid_objects(object_set)
        kept = [
            o for o in objects if max_min_extent_m is None or min_extent_m(o) <= max_min_extent_m
        ]
        log.info(
            "%s: %d objects (%d invalid, %d too wide for the gripper)",
            object_set,
            len(kept),
            len(rejects),
            len(objects) - len(kept),
        )
        pool += kept
    if not pool:
        raise ConfigError(f"no usable clutter object in {settings}")
    return pool


def _object_specs(node: Any, where: str) -> list[tuple[dict[str, Any], ObjectSetConfig]]:
    """Each ``objects`` node of ``node`` (one or a list) with its settings; a mesh folder that
    does not exist is skipped with a warning (the YCB copy is optional).
    """
    values = to_container(node)
    specs = [values] if isinstance(values, dict) else list(values or [])
    out = []
    for i, spec in enumerate(specs):
        key = where if isinstance(values, dict) else f"{where}[{i}]"
        if not isinstance(spec, dict) or not ("_target_" in spec or "kind" in spec):
            raise ConfigError(f"{key}: each object set needs a _target_, got {spec!r}")
        root = spec.get("root", "")
        if root is None or (root != "" and not Path(str(root)).is_dir()):
            log.warning("%s: skipping mesh folder %s (not found)", key, root)
            continue
        out.append((spec, object_settings(spec, key)))
    return out


# --------------------------------------------------------------------------------- clutter
def run_clutter_sets(
    cfg: DictConfig, gripper: GripperSpec, out: Path
) -> tuple[dict[str, Any], dict[str, float]]:
    """The clutter protocol on each object set of ``clutter.sets``; writes clutter.json/png."""
    from graspnet2.eval.clutter import run_clutter
    from graspnet2.sim.clutter_world import ClutterWorldConfig

    ccfg = cfg.clutter
    protocol = clutter_protocol(ccfg.protocol)
    changes = {k: ccfg.get(k) for k in ("rounds", "seeds") if ccfg.get(k) is not None}
    if "seeds" in changes:
        changes["seeds"] = tuple(int(s) for s in changes["seeds"])
    if changes:
        protocol = protocol.replace(**changes)
    fraction = ccfg.get("graspable_fraction")
    max_extent = None if fraction is None else float(fraction) * gripper.max_opening_m
    world = to_dataclass(ClutterWorldConfig, ccfg.get("world"), "clutter.world")
    workers = worker_count(int(cfg.num_workers), protocol.rounds * len(protocol.seeds))
    factory = planner_factory(cfg.grasp_planner)
    summaries: dict[str, Any] = {}
    metrics: dict[str, float] = {}
    for set_name in ccfg.sets:
        if set_name not in CLUTTER_SETS:
            raise ConfigError(f"clutter.sets: {set_name!r} is not one of {CLUTTER_SETS}")
        found = _object_specs(ccfg.get(f"{set_name}_objects"), f"clutter.{set_name}_objects")
        specs = [spec for spec, _ in found]
        if not specs:
            log.warning("clutter: no %s object set available; skipped", set_name)
            continue
        log.info("clutter: %s objects, protocol %s, %d workers", set_name, protocol.name, workers)
        summary = run_clutter(
            factory,
            functools.partial(load_clutter_objects, [o for _, o in found], max_extent),
            protocol,
            out / "clutter" / protocol.name / set_name,
            workers=workers,
            gripper=gripper,
            world_config=world,
        )
        summaries[set_name] = {"objects": specs, **_summary_dict(summary)}
        metrics.update(
            {f"clutter/{set_name}/{k.split('/', 1)[1]}": v for k, v in summary.metrics().items()}
        )
    if not summaries:
        raise ConfigError("clutter: no object set to run (check clutter.sets and the object roots)")
    report = {"protocol": dataclasses.asdict(protocol), "sets": summaries}
    atomic_write_json(out / "clutter.json", report, indent=1, default=str)
    plot_clutter(summaries, protocol.name, out / "clutter.png")
    return report, metrics


def _summary_dict(summary: Any) -> dict[str, Any]:
    values = dataclasses.asdict(summary)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in values.items()}


def clutter_protocol(node: Any) -> ClutterProtocol:
    """The protocol of a ``clutter.protocol`` node (conf/clutter/protocol/*.yaml), or of the
    name of one of those files (``clutter.protocol: vgn_pile`` in a config from before the
    ``clutter/protocol`` group reads that file).

    Raises:
        ConfigError: an unknown protocol name or key, or a value the protocol refuses.
    """
    from graspnet2.eval.clutter import ClutterProtocol

    if isinstance(node, str):
        path = CONFIG_DIR / "clutter" / "protocol" / f"{node}.yaml"
        if not path.is_file():
            names = sorted(p.stem for p in path.parent.glob("*.yaml"))
            raise ConfigError(f"clutter.protocol: no protocol {node!r}; the protocols: {names}")
        from omegaconf import OmegaConf

        node = OmegaConf.load(path)
    try:
        protocol = instantiate_node(node, "clutter.protocol")
    except EvaluationError as exc:
        raise ConfigError(f"clutter.protocol: {exc}") from exc
    if not isinstance(protocol, ClutterProtocol):
        raise ConfigError(f"clutter.protocol builds a {type(protocol).__name__}, not a protocol")
    return protocol


def oracle_references(out: Path, cfg: DictConfig) -> dict[str, dict[str, Any]]:
    """Clutter reports of label-oracle runs next to ``out`` (same run, protocol and gripper).

    The oracle (``grasp_planner=label_oracle``) executes the labels on the true scene: its
    rates are the ceiling of a planner that learned the labels, shown next to every other
    planner's clutter table. Returns planner name -> its ``clutter.json``.
    """
    refs: dict[str, dict[str, Any]] = {}
    if not out.parent.is_dir():
        return refs
    gripper = json.loads(json.dumps(to_container(cfg.gripper), default=str))
    protocol = clutter_protocol(cfg.clutter.protocol).name
    for other in sorted(out.parent.iterdir()):
        if other == out or not (other / "clutter.json").is_file():
            continue
        try:
            planner = json.loads((other / "planner.json").read_text())
            clutter = json.loads((other / "clutter.json").read_text())
        except (OSError, ValueError):
            continue
        if not is_label_oracle(planner.get("grasp_planner")):
            continue
        if planner.get("gripper") != gripper:
            continue
        if clutter.get("protocol", {}).get("name") != protocol:
            continue
        refs[str(planner["grasp_planner"].get("name") or other.name)] = clutter
    return refs


# ------------------------------------------------------------------------------------- run
def _check_planner_fingerprint(out: Path, cfg: DictConfig) -> None:
    """Refuse to resume into a directory of another planner or gripper (the per-view and
    per-round records check their own settings, not the planner's).
    """
    fingerprint = {
        "grasp_planner": to_container(cfg.grasp_planner),
        "gripper": to_container(cfg.gripper),
    }
    path = out / "planner.json"
    if path.is_file():
        previous = json.loads(path.read_text())
        if isinstance(previous.get("grasp_planner"), dict):  # a run from before _target_
            previous["grasp_planner"] = targets_for_kinds(
                previous["grasp_planner"], "grasp_planner"
            )
        if previous != json.loads(json.dumps(fingerprint, default=str)):
            changed = sorted(
                k
                for k in set(previous.get("grasp_planner", {})) | set(fingerprint["grasp_planner"])
                if previous.get("grasp_planner", {}).get(k) != fingerprint["grasp_planner"].get(k)
            )
            raise ConfigError(
                f"{out} holds results of another planner configuration (changed: "
                f"{changed or ['gripper']}); pass overwrite=true, or another out= / run_name="
            )
    atomic_write_json(path, fingerprint, indent=1, default=str)


def run(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.grasp_planner`` on ``cfg.tasks``; results under ``cfg.out``.

    Returns:
        Flat metrics: ``rahp`` and ``rahp/...``, ``clutter/{known,novel}/success_rate`` etc.

    Raises:
        ConfigError: an unknown task, planner key or ``_target_``; nothing to evaluate.
    """
    validate_config(cfg)
    tasks = list(cfg.tasks)
    unknown = sorted(set(tasks) - set(TASKS))
    if unknown or not tasks:
        raise ConfigError(f"tasks must be a non-empty subset of {list(TASKS)}, got {tasks}")
    out = Path(cfg.out)
    if cfg.get("overwrite") and out.exists():
        shutil.rmtree(out)
    ensure_writable_dir(out, "out")
    gripper = to_dataclass(GripperSpec, cfg.gripper, "gripper")
    _check_planner_fingerprint(out, cfg)
    np.random.seed(int(cfg.seed))  # only for third-party code; ours takes explicit generators
    metrics: dict[str, float] = {}
    rahp_report = clutter_report = None
    name = planner_name(cfg.grasp_planner)
    if "rahp" in tasks:
        threads = cfg.grasp_planner.get("torch_threads")
        planner = build_planner(rahp_planner_node(cfg))
        if threads:
            log.info("rahp: planner with %s torch thread(s)", threads)
        if needs_scene_state(planner):
            log.warning(
                "rahp: skipped for %s: it is a privileged oracle planner (it reads the true "
                "scene), which RAHP does not provide; its measure is clutter removal",
                name,
            )
        else:
            rahp_report, m = run_rahp(cfg, planner, out)
            metrics.update(m)
    if "clutter" in tasks:
        clutter_report, m = run_clutter_sets(cfg, gripper, out)
        metrics.update(m)
    oracle = is_label_oracle(cfg.grasp_planner)
    references = None if oracle or clutter_report is None else oracle_references(out, cfg)
    text = markdown_report(name, rahp_report, clutter_report, references)
    (out / "report.md").write_text(text)
    atomic_write_json(
        out / "report.json",
        {
            "planner": to_container(cfg.grasp_planner),
            "metrics": {k: finite_or_none(v) for k, v in metrics.items()},
            "rahp": rahp_report,
            "clutter": clutter_report,
            "label_oracle": references or None,
        },
        indent=1,
        default=str,
    )
    log.info("evaluation written to %s\n%s", out, text)
    return metrics
