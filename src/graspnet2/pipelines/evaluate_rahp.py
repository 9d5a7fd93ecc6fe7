"""The ``rahp`` task of ``evaluate.py`` (paper VI.A): RAHP of one planner on labelled views.

Every dataset of ``rahp.datasets`` is evaluated on its ``rahp.split`` against the object models
it was generated from (recovered from its ``_done/settings.json``); per-view records go to
``OUT/rahp/NAME.jsonl`` as they finish, so a rerun resumes. Writes ``rahp.json``,
``pr_curves.png`` and ``calibration.json`` (the category threshold that reaches the target
precision on the pooled views, and the thresholds at the lower targets;
``scripts/export_checkpoint.py --calibration`` stores one in a release checkpoint, where the
predictor picks it up).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig

from graspnet2.atomic import atomic_write_json
from graspnet2.data.manifest import load_manifest
from graspnet2.data.schema import SPLITS
from graspnet2.pipelines.config import ConfigError, to_container, to_dataclass
from graspnet2.pipelines.evaluate_report import finite_or_none
from graspnet2.vis.plots import plot_pr_curves

if TYPE_CHECKING:
    from graspnet2.eval.judges.scenes import LabellingSetup
    from graspnet2.eval.rahp import RahpConfig, RahpResult

log = logging.getLogger(__name__)

#: precision targets reported next to RAHP's (recall at 95 %, 90 % and 50 % precision)
EXTRA_PRECISION_TARGETS = (0.95, 0.9, 0.5)


def rahp_planner_node(cfg: DictConfig) -> dict[str, Any]:
    """The planner node RAHP runs: a planner with a confidence threshold (the network's
    ``predictor``) gets ``rahp.sweep_threshold``, so that the sweep sees the whole
    precision-recall curve; clutter removal, the API and predict.py keep the checkpoint's
    calibrated threshold (``rahp.sweep_threshold=null`` keeps it here too).
    """
    node = dict(to_container(cfg.grasp_planner) or {})
    floor = cfg.rahp.get("sweep_threshold")
    if isinstance(node.get("predictor"), dict) and floor is not None:
        node["predictor"] = {**node["predictor"], "category_threshold": float(floor)}
    return node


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
    # the threshold at each lower target too: a CPU-trained network rarely reaches 99 %, and
    # export_checkpoint.py --precision P takes the one of the target the release is held to
    thresholds = {
        str(target): finite_or_none(main.curve.recall_at_precision(target)[1])
        for target in (config.target_precision, *EXTRA_PRECISION_TARGETS)
    }
    atomic_write_json(
        path,
        {
            "category_threshold": main.threshold,
            "target_precision": config.target_precision,
            "thresholds_at_precision": thresholds,
            "rahp": finite_or_none(main.rahp),
            "views": main.num_views,
            "datasets": [n for n in results if n != "all"],
        },
        indent=1,
    )
