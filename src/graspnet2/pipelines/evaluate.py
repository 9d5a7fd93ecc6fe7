"""Evaluation pipeline: ``run(cfg)`` measures one planner by RAHP and simulated clutter removal.

* ``rahp`` (paper VI.A): every dataset of ``rahp.datasets`` is evaluated on its test split
  against the object models it was generated from (recovered from its ``_done/settings.json``);
  per-view records go to ``OUT/rahp/NAME.jsonl`` as they finish, so a rerun resumes. Writes
  ``rahp.json``, ``pr_curves.png`` and ``calibration.json`` (the category threshold that
  reaches the target precision on the pooled views; ``scripts/export_checkpoint.py
  --calibration`` stores it in a release checkpoint, where the predictor picks it up).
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
from graspnet2.data.manifest import load_manifest
from graspnet2.data.schema import SPLITS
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
from graspnet2.vis.plots import plot_clutter, plot_pr_curves
from graspnet2.workers import worker_count

if TYPE_CHECKING:
    from graspnet2.eval.clutter import ClutterProtocol
    from graspnet2.eval.judges.scenes import LabellingSetup
    from graspnet2.eval.rahp import RahpConfig, RahpResult

log = logging.getLogger(__name__)

TASKS = ("rahp", "clutter")
CLUTTER_SETS = ("known", "novel")
#: precision targets reported next to RAHP's (recall at 95 %, 90 % and 50 % precision)
EXTRA_PRECISION_TARGETS = (0.95, 0.9, 0.5)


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


# ------------------------------------------------------------------------------------ RAHP
def run_rahp(cfg: DictConfig, planner: Any, out: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """RAHP per dataset and pooled; writes rahp.json, pr_curves.png, calibration.json."""
    rcfg = cfg.rahp
    config, max_views = _rahp_settings(rcfg)
    results: dict[str, RahpResult] = {}
    for entry in _rahp_entries(rcfg, cfg.paths.output_dir):
        evaluated = _evaluate_rahp_dataset(entry, rcfg, config, max_views, planner, out)
        if evaluated is not None:
            name, result = evaluated
            results[name] = result
    if not results:
        raise ConfigError(
            "rahp: none of rahp.datasets holds a generated dataset; generate one "
            "(datagen/generate.py stage=scenes) or set tasks=[clutter]"
        )
    results = _with_pooled_result(results, config)
    report = _rahp_report(results, str(rcfg.get("judge") or "analytic"))
    atomic_write_json(out / "rahp.json", report, indent=1)
    plot_pr_curves(results, out / "pr_curves.png")
    main = next(iter(results.values()))
    _write_calibration(out / "calibration.json", main, config, results)
    metrics = {
        f"rahp/{name}/{k}" if name != "all" or len(results) == 1 else f"rahp/{k}": v
        for name, res in results.items()
        for k, v in res.metrics().items()
    }
    metrics["rahp"] = main.rahp
    return report, metrics


def _rahp_settings(rcfg: DictConfig) -> tuple[RahpConfig, int | None]:
    """The matching config and view limit of ``rahp`` (validated, with its split)."""
    from graspnet2.eval.rahp import RahpConfig

    config = to_dataclass(RahpConfig, rcfg.get("config"), "rahp.config")
    if rcfg.split not in SPLITS:
        raise ConfigError(f"rahp.split={rcfg.split!r}: must be one of {list(SPLITS)}")
    max_views = rcfg.get("max_views")
    if max_views is not None and (isinstance(max_views, bool) or not isinstance(max_views, int)):
        raise ConfigError(f"rahp.max_views={max_views!r}: expected an integer or null (all views)")
    return config, max_views


def _rahp_entries(rcfg: DictConfig, output_dir: str | Path) -> list[Any]:
    """The ``rahp.datasets`` entries (roots or dicts) that exist, else the fallback's roots."""
    from graspnet2.pipelines.rahp_data import ensure_rahp_dataset

    available = {str(r) for r in ensure_rahp_dataset(rcfg, output_dir)}
    return [
        e
        for e in to_container(rcfg.datasets) or []
        if str(e["root"] if isinstance(e, dict) else e) in available
    ] or sorted(available)


def _evaluate_rahp_dataset(
    entry: Any,
    rcfg: DictConfig,
    config: RahpConfig,
    max_views: int | None,
    planner: Any,
    out: Path,
) -> tuple[str, RahpResult] | None:
    """(name, result) of RAHP on one dataset's split; None (logged) when it is skipped."""
    from graspnet2.eval.rahp import evaluate_rahp, iter_split
    from graspnet2.pipelines.rahp_data import apply_check_overrides, rahp_judge

    root = Path(entry["root"] if isinstance(entry, dict) else entry)
    name = root.parent.name if root.name == "dataset" else root.name
    if not (root / "_done" / "settings.json").is_file():
        log.warning("rahp: skipping %s (no generated dataset there)", root)
        return None
    setup = _dataset_labelling(entry, root)
    if setup is None:
        return None
    log.info("rahp: %s (%s), split %s", name, setup.object_set, rcfg.split)
    check = rcfg.get("check")
    setup = dataclasses.replace(setup, config=apply_check_overrides(setup.config, check))
    builder = setup.builder()
    judge, run_config, stem = rahp_judge(rcfg, builder, config, name)
    try:
        return name, evaluate_rahp(
            planner,
            iter_split(root, rcfg.split),
            builder,
            config=run_config,
            records_path=out / "rahp" / f"{stem}.jsonl",
            max_views=max_views,
            name=getattr(planner, "name", None),
            total=load_manifest(root).num_samples(rcfg.split),
            judge=judge,
        )
    finally:
        if judge is not None:
            judge.close()


def _dataset_labelling(entry: Any, root: Path) -> LabellingSetup | None:
    """The labelling a dataset was made with, with the entry's ``objects`` overrides; None
    (logged) when it cannot be loaded.
    """
    from graspnet2.eval.judges.scenes import labelling_from_dataset

    overrides = dict((entry.get("objects") or {}) if isinstance(entry, dict) else {})
    if overrides.pop("kind", None) is not None:
        log.warning("rahp: %s: objects.kind comes from the dataset's settings; ignored", root)
    try:
        return labelling_from_dataset(root, **overrides)
    except Exception as exc:  # noqa: BLE001 (one missing object set must not stop the rest)
        log.warning("rahp: skipping %s: %s", root, exc)
        return None


def _with_pooled_result(
    results: dict[str, RahpResult], config: RahpConfig
) -> dict[str, RahpResult]:
    """``results`` with the records of every dataset pooled first as ``all`` (if several)."""
    from graspnet2.eval.rahp import RahpResult

    if len(results) > 1:
        first = next(iter(results.values()))
        pooled = RahpResult.from_records(
            [r for res in results.values() for r in res.records], config, first.name
        )
        results = {"all": pooled, **results}
    return results


def _rahp_report(results: dict[str, RahpResult], judge: str) -> dict[str, Any]:
    """The content of rahp.json: each result's summary with the extra precision targets."""
    report = {name: {"judge": judge, **res.to_json(views=False)} for name, res in results.items()}
    # 99 % precision is rarely reached by short CPU-trained planners: lower targets too, so
    # that such planners can still be told apart (the same pooled curve)
    for name, res in results.items():
        for target in EXTRA_PRECISION_TARGETS:
            recall, _, _ = res.curve.recall_at_precision(target)
            report[name]["metrics"][f"recall_at_p{round(100 * target)}"] = finite_or_none(recall)
        # and averaged over views (eval.rahp.views: a per-view oracle threshold; one threshold)
        views = res.view_metrics(EXTRA_PRECISION_TARGETS)
        report[name]["metrics"].update({k: finite_or_none(v) for k, v in views.items()})
    if "all" in report:  # scene ids restart in every dataset: count them per dataset
        report["all"]["metrics"]["num_scenes"] = float(
            sum(res.num_scenes for n, res in results.items() if n != "all")
        )
    return report


def _write_calibration(
    path: Path, main: RahpResult, config: RahpConfig, results: dict[str, RahpResult]
) -> None:
    """calibration.json: the category threshold of ``main`` at the target precision."""
    atomic_write_json(
        path,
        {
            "category_threshold": main.threshold,
            "target_precision": config.target_precision,
            "rahp": finite_or_none(main.rahp),
            "views": main.num_views,
            "datasets": [n for n in results if n != "all"],
        },
        indent=1,
    )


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
        planner = build_planner(cfg.grasp_planner)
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
