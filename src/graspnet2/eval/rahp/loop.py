"""Recall at high precision (RAHP, paper VI.A): match predicted grasps to label grasps, sweep.

For every test view the planner sees the OBSERVED cloud (ground and object points; the label
points Algorithm 1 adds to y_t are left out, they would give the labels away). Each predicted
grasp is checked analytically (:mod:`graspnet2.eval.judges.analytic`: collision -> negative, else
Q_c > 0 on the object between the fingers -> positive). Then, over a threshold t on the
planner's confidence (``GraspSet.category_prob``), pooled over all views:

* precision(t) = positive predictions with confidence >= t / predictions with confidence >= t;
* recall(t) = label grasps found by a positive prediction with confidence >= t / label grasps;
* RAHP = the largest recall(t) with precision(t) >= ``target_precision`` (99 %), reported with
  the lowest such t; 0 when no threshold reaches the target.
* AP = sum_i (recall_i - recall_{i-1}) precision_i over the thresholds, descending (the step
  area under the curve; recall is of the labels, so it ends below 1 and AP <= the final recall).

Counting decisions:

* Labels per view: the sample's ``grasps`` are ALL the scene's collision-free label grasps
  (majors or their collision-free supplementary fall-back, world frame). By default a view
  counts only those the camera saw: the grasp point p has an observed point within
  ``visibility_radius_m`` (1 mm, the labelling's R: exactly the p_pos points of the view's
  y_t), as the paper's recall is per cloud (Fig. 6). ``labels="all"`` counts every scene
  label in every view. Either way a label counts once per view, and views are pooled, so a
  scene's label seen by 3 cameras counts 3 times (once per cloud).
* Found: a label (p, n, r) is found by a positive prediction (p', n', r') when |p - p'| <=
  ``position_tol_m`` (10 mm: grasp points, the surface point; depth is ignored because a
  label's supplementary grasps share its (p, n, r) and differ only in depth, so this matches
  the label and its supplementary grasps alike), angle(n, n') <= ``approach_tol_deg`` (30 deg),
  angle(r, +-r') <= ``opening_tol_deg`` (30 deg; r ~ -r) and, with ``same_object``, the
  prediction closes on the label's object. One prediction may find several labels (labels
  closer than the tolerance are found together).

:func:`evaluate_rahp` writes one JSON line per view (``records_path``) as it goes and resumes
from it by (scene_id, view_index).

This module is the loop; the settings and the matching are in :mod:`.matching`, the view
records and the pooled result in :mod:`.records`, the curve and its plot in
:mod:`.pr_curve`, the readings averaged over views (beside the pooled one) in
:mod:`.views`.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from tqdm import tqdm

from graspnet2.data.schema import SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import GraspPlanner, PlannerInput, call_planner, planner_name
from graspnet2.eval.judges.analytic import GraspCheckConfig
from graspnet2.eval.judges.scenes import SceneBuilder
from graspnet2.eval.rahp.matching import (
    RECORDS_FORMAT,
    RECORDS_VERSION,
    LabelGrasps,
    RahpConfig,
    match_labels,
    observed_points,
)
from graspnet2.eval.rahp.records import RahpResult, ViewRecord
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectSet

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# per view


def planner_input(sample: SceneSample, config: RahpConfig) -> PlannerInput:
    """What the planner observes of ``sample`` (scene frame = the dataset's world frame)."""
    points = (
        observed_points(sample)
        if config.input_points == "observed"
        else sample.points_world.astype(np.float64)
    )
    intr = sample.meta["intrinsics"]
    return PlannerInput(
        points_scene=points,
        intrinsics=CameraIntrinsics(
            width=int(intr["width"]),
            height=int(intr["height"]),
            fx=float(intr["fx"]),
            fy=float(intr["fy"]),
            cx=float(intr["cx"]),
            cy=float(intr["cy"]),
        ),
        T_scene_cam=np.asarray(sample.meta["T_world_cam"], dtype=np.float64),
        seed=(int(config.seed) + zlib.crc32(sample.key.encode())) % 2**31,
    )


def evaluate_view(
    planner: GraspPlanner,
    sample: SceneSample,
    builder: SceneBuilder,
    config: RahpConfig,
    judge: Any = None,
) -> ViewRecord:
    """Run the planner on one view, check its grasps and match them to the view's labels.

    ``judge`` (default: ``builder``, the analytic check) gives the view's checker by
    ``judge.checker(sample)``; e.g. :class:`graspnet2.eval.judges.simulated.SimulatedCheck`.
    """
    observation = planner_input(sample, config)
    result = call_planner(planner, observation)
    grasps = result.grasps
    num_returned = len(grasps)
    if config.max_grasps is not None and len(grasps) > config.max_grasps:
        order = np.argsort(-grasps.category_prob, kind="stable")[: int(config.max_grasps)]
        grasps = grasps[np.sort(order)]
    t0 = time.perf_counter()
    if grasps.frame not in ("scene", "world"):
        raise EvaluationError(
            f"planner {planner_name(planner)} returned grasps in frame {grasps.frame!r}; "
            "RAHP needs the scene frame"
        )
    check = (builder if judge is None else judge).checker(sample).check(grasps)
    labels = LabelGrasps.from_sample(sample, config)
    label_conf = match_labels(labels, grasps, check, config)
    return ViewRecord(
        scene_id=sample.scene_id,
        view_index=sample.view_index,
        seconds=result.seconds,
        check_seconds=time.perf_counter() - t0,
        error=result.error,
        num_input_points=len(observation.points_scene),
        num_returned=num_returned,
        confidence=grasps.category_prob.copy(),
        outcome=check.outcome.copy(),
        label_confidence=label_conf,
        label_object=labels.object_index,
        num_scene_labels=labels.num_scene,
    )


# --------------------------------------------------------------------------------------------
# the loop


def evaluate_rahp(
    planner: GraspPlanner,
    samples: Iterable[SceneSample],
    object_set: ObjectSet | SceneBuilder,
    gripper: GripperSpec | None = None,
    config: RahpConfig | None = None,
    progress: bool = True,
    *,
    check_config: GraspCheckConfig | None = None,
    records_path: str | Path | None = None,
    max_views: int | None = None,
    name: str | None = None,
    total: int | None = None,
    judge: Any = None,
) -> RahpResult:
    """RAHP of ``planner`` over test views.

    Args:
        planner: any ``planner(PlannerInput) -> GraspSet`` (scene frame; confidence =
            ``category_prob``).
        samples: the test views (e.g. :func:`iter_split`); views of one scene should be
            consecutive, so its collision and mesh set-up is built once.
        object_set: the object set the dataset was made of, or a ready :class:`SceneBuilder`
            (from :meth:`LabellingSetup.builder`), which then also fixes gripper and check
            config.
        gripper: the dataset's gripper (required with an object set).
        config: matching and sweep settings.
        progress: show a tqdm bar (per-view lines are logged at DEBUG level).
        check_config: the labelling settings (default: the labelling defaults).
        records_path: a JSONL file of per-view records, appended as views finish; an
            existing one is resumed: its views are not run again.
        max_views: stop after this many views (resumed ones included).
        name: the planner's name in reports (default: ``planner.name`` or its type).
        total: how many views ``samples`` holds, for the progress bar.
        judge: what judges the grasps, anything with ``checker(sample).check(grasps) ->
            GraspCheck`` (default: the analytic check of ``object_set``'s builder; e.g.
            :class:`graspnet2.eval.judges.simulated.SimulatedCheck`, simulated execution).

    Raises:
        EvaluationError: on an inconsistent set-up or a records file of other settings.
    """
    config = config or RahpConfig()
    if not isinstance(config, RahpConfig):
        raise EvaluationError(f"config must be a RahpConfig, got {type(config).__name__}")
    if gripper is not None and not isinstance(gripper, GripperSpec):
        raise EvaluationError(f"gripper must be a GripperSpec, got {type(gripper).__name__}")
    name = name or planner_name(planner)
    builder = _scene_builder(object_set, gripper, check_config)
    done, writer = _open_records(records_path, config, name)
    t_start = time.perf_counter()
    bar = tqdm(
        total=total if max_views is None or total is None else min(total, max_views),
        desc=f"RAHP {name}",
        unit="view",
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        views = _view_records(planner, samples, builder, config, judge, done, max_views)
        records = _record_views(views, writer, bar, name, t_start)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    result = RahpResult.from_records(records, config, name)
    _log_result(name, result)
    return result


def _scene_builder(
    object_set: ObjectSet | SceneBuilder,
    gripper: GripperSpec | None,
    check_config: GraspCheckConfig | None,
) -> SceneBuilder:
    """The ready builder, or one of the object set with the dataset's gripper."""
    if isinstance(object_set, SceneBuilder):
        return object_set
    if gripper is None:
        raise EvaluationError("evaluate_rahp needs the dataset's gripper with an object set")
    return SceneBuilder(object_set, gripper, check_config)


def _open_records(
    records_path: str | Path | None, config: RahpConfig, name: str
) -> tuple[dict[tuple[str, int], ViewRecord], TextIO | None]:
    """The views already in ``records_path`` and the file open to append (header first)."""
    if records_path is None:
        return {}, None
    records_path = Path(records_path)
    _drop_partial_last_line(records_path)
    done = _read_records(records_path, config, name)
    if done:
        log.info("resuming RAHP of %s: %d views in %s", name, len(done), records_path)
    records_path.parent.mkdir(parents=True, exist_ok=True)
    new_file = not records_path.is_file() or records_path.stat().st_size == 0
    writer = records_path.open("a")
    if new_file:
        writer.write(json.dumps(_header(config, name)) + "\n")
        writer.flush()
    return done, writer


def _view_records(
    planner: GraspPlanner,
    samples: Iterable[SceneSample],
    builder: SceneBuilder,
    config: RahpConfig,
    judge: Any,
    done: dict[tuple[str, int], ViewRecord],
    max_views: int | None,
) -> Iterator[tuple[SceneSample, ViewRecord, bool]]:
    """(sample, record, resumed) per view, at most ``max_views``: from ``done`` or evaluated."""
    for count, sample in enumerate(samples):
        if max_views is not None and count >= max_views:
            return
        key = (sample.scene_id, sample.view_index)
        if key in done:
            yield sample, done[key], True
        else:
            yield sample, evaluate_view(planner, sample, builder, config, judge), False


def _record_views(
    views: Iterable[tuple[SceneSample, ViewRecord, bool]],
    writer: TextIO | None,
    bar: tqdm,
    name: str,
    t_start: float,
) -> list[ViewRecord]:
    """The views' records; new ones are appended to ``writer``, counted on the bar, logged."""
    records: list[ViewRecord] = []
    for sample, record, resumed in views:
        records.append(record)
        if resumed:
            bar.update()
            continue
        if writer is not None:
            writer.write(json.dumps(record.to_json()) + "\n")
            writer.flush()
        bar.update()
        bar.set_postfix(
            positive=int(sum(int(r.positive.sum()) for r in records)),
            found=int(sum(int(np.isfinite(r.label_confidence).sum()) for r in records)),
            refresh=False,
        )
        _log_view(name, len(records), sample, record, t_start)
    return records


def _log_view(name: str, n: int, sample: SceneSample, record: ViewRecord, t_start: float) -> None:
    """The DEBUG line of the run's ``n``-th view (the run started at ``t_start``)."""
    if log.isEnabledFor(logging.DEBUG):
        log.debug(
            "RAHP %s view %d %s: %d grasps (%d positive), %d/%d labels found, "
            "planner %.3f s, check %.2f s, %.0f s so far",
            name,
            n,
            sample.key,
            len(record.confidence),
            int(record.positive.sum()),
            int(np.isfinite(record.label_confidence).sum()),
            len(record.label_confidence),
            record.seconds,
            record.check_seconds,
            time.perf_counter() - t_start,
        )


def _log_result(name: str, result: RahpResult) -> None:
    """The INFO line of the run's result."""
    log.info(
        "RAHP %s: %.4f at threshold %s (precision %.4f), AP %.4f over %d views of %d scenes, "
        "%d labels, %.3f s per view",
        name,
        result.rahp,
        result.threshold,
        result.precision_at_rahp,
        result.average_precision,
        result.num_views,
        result.num_scenes,
        result.num_labels,
        result.seconds_per_view,
    )


def _header(config: RahpConfig, name: str) -> dict[str, Any]:
    return {
        "format": RECORDS_FORMAT,
        "version": RECORDS_VERSION,
        "planner": name,
        "config": config.record_fingerprint(),
    }


def _drop_partial_last_line(path: Path) -> None:
    """Cut a last line that a killed run left without its newline: the next record appended
    would be glued to it and lost too (that view, or the header, is written again).
    """
    if not path.is_file():
        return
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return
    keep = data.rfind(b"\n") + 1
    log.warning("%s: dropping a line cut off by an interrupted run; that view runs again", path)
    with open(path, "r+b") as handle:
        handle.truncate(keep)


def _read_records(path: Path, config: RahpConfig, name: str) -> dict[tuple[str, int], ViewRecord]:
    if not path.is_file() or path.stat().st_size == 0:
        return {}
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0])
    except ValueError as exc:
        raise EvaluationError(f"{path}: the first line is not a RAHP records header") from exc
    if header.get("format") != RECORDS_FORMAT:
        raise EvaluationError(f"{path} is not a RAHP records file")
    expected = json.loads(json.dumps(_header(config, name)))
    if header.get("planner") != name or header.get("config") != expected["config"]:
        raise EvaluationError(
            f"{path} holds records of planner {header.get('planner')!r} with "
            f"{header.get('config')}; this run is {name!r} with {expected['config']}: "
            "use another records_path or delete the file"
        )
    out: dict[tuple[str, int], ViewRecord] = {}
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            record = ViewRecord.from_json(json.loads(line))
        except (ValueError, EvaluationError) as exc:  # a line cut off by a crash
            log.warning("%s line %d unreadable (%s): that view is run again", path, n, exc)
            continue
        out[record.key] = record
    return out


def iter_split(
    dataset_dir: str | Path, split: str = "test", max_views: int | None = None
) -> Iterator[SceneSample]:
    """The samples of one split of a dataset directory, shard by shard (views of a scene are
    consecutive), at most ``max_views``.
    """
    from graspnet2.data.manifest import load_manifest
    from graspnet2.data.shards import iter_shard

    manifest = load_manifest(dataset_dir)
    count = 0
    for shard in manifest.shards.get(split, ()):
        for sample in iter_shard(shard.path):
            if max_views is not None and count >= max_views:
                return
            count += 1
            yield sample
