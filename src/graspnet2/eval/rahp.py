"""Recall at high precision (RAHP, paper VI.A): match predicted grasps to label grasps, sweep.

For every test view the planner sees the OBSERVED cloud (ground and object points; the label
points Algorithm 1 adds to y_t are left out, they would give the labels away). Each predicted
grasp is checked analytically (:mod:`graspnet2.eval.grasp_check`: collision -> negative, else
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
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from graspnet2.data.schema import PointSource, SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_check import GraspCheck, GraspCheckConfig, Outcome, SceneBuilder
from graspnet2.eval.planner import GraspPlanner, PlannerInput, call_planner, planner_name
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectSet

log = logging.getLogger(__name__)

RECORDS_FORMAT = "graspnet2.rahp_records"
RECORDS_VERSION = 1
LABEL_MODES = ("visible", "all")
INPUT_MODES = ("observed", "all")
_OBSERVED_SOURCES = (int(PointSource.GROUND), int(PointSource.OBSERVED))
# config fields that change a view record (the target precision only changes the sweep)
_RECORD_KEYS = (
    "position_tol_m",
    "approach_tol_deg",
    "opening_tol_deg",
    "same_object",
    "labels",
    "visibility_radius_m",
    "input_points",
    "max_grasps",
    "seed",
)


@dataclass(frozen=True)
class RahpConfig:
    """Matching, counting and the sweep (decisions in the module docstring).

    Attributes:
        position_tol_m: grasp points closer than this match, metres.
        approach_tol_deg: approach vectors n within this angle match, degrees.
        opening_tol_deg: opening axes r within this angle, up to sign, match, degrees.
        same_object: a prediction must close on the label's object to find it.
        target_precision: the precision RAHP is read at (0.99).
        labels: "visible" (label grasp points seen in the view) or "all" (the scene's).
        visibility_radius_m: a label is visible when an observed point lies this close to p.
        input_points: "observed" (ground and object points: what a camera gives) or "all"
            (the training cloud y_t including the added label points: leaks the labels).
        max_grasps: check at most this many predictions per view, the most confident first
            (None: all of them; the check costs about 1 ms per grasp).
        seed: base seed of the planner inputs (each view adds a hash of its key).
    """

    position_tol_m: float = 0.010
    approach_tol_deg: float = 30.0
    opening_tol_deg: float = 30.0
    same_object: bool = True
    target_precision: float = 0.99
    labels: str = "visible"
    visibility_radius_m: float = 0.001
    input_points: str = "observed"
    max_grasps: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.position_tol_m) and 0 < self.position_tol_m < 0.2):
            raise EvaluationError(
                f"position_tol_m must be in (0, 0.2) metres, got {self.position_tol_m}"
            )
        for name in ("approach_tol_deg", "opening_tol_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 < value <= 180):
                raise EvaluationError(f"{name} must be in (0, 180] degrees, got {value}")
        if not 0 < self.target_precision <= 1:
            raise EvaluationError(
                f"target_precision must be in (0, 1], got {self.target_precision}"
            )
        if self.labels not in LABEL_MODES:
            raise EvaluationError(f"labels must be one of {LABEL_MODES}, got {self.labels!r}")
        if self.input_points not in INPUT_MODES:
            raise EvaluationError(
                f"input_points must be one of {INPUT_MODES}, got {self.input_points!r}"
            )
        if not (np.isfinite(self.visibility_radius_m) and self.visibility_radius_m > 0):
            raise EvaluationError(
                f"visibility_radius_m must be > 0 metres, got {self.visibility_radius_m}"
            )
        if self.max_grasps is not None and int(self.max_grasps) < 1:
            raise EvaluationError(f"max_grasps must be >= 1 or None, got {self.max_grasps}")

    def record_fingerprint(self) -> dict[str, Any]:
        """The fields a stored view record depends on (resume refuses other values)."""
        return {k: getattr(self, k) for k in _RECORD_KEYS}


# --------------------------------------------------------------------------------------------
# labels and matching


@dataclass(frozen=True, eq=False)
class LabelGrasps:
    """The label grasps a view is scored against (world frame, metres, unit vectors).

    Attributes:
        points: (L, 3) grasp points p.
        approach: (L, 3) n.
        opening: (L, 3) r.
        object_index: (L,) index into the sample's ``meta["object_names"]``.
        num_scene: how many label grasps the whole scene has.
    """

    points: np.ndarray
    approach: np.ndarray
    opening: np.ndarray
    object_index: np.ndarray
    num_scene: int

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def from_sample(cls, sample: SceneSample, config: RahpConfig) -> LabelGrasps:
        """The scene's label grasps, restricted to the visible ones unless ``labels="all"``."""
        g = sample.grasps
        keep = np.ones(sample.num_grasps, dtype=bool)
        if config.labels == "visible" and sample.num_grasps:
            observed = observed_points(sample)
            if len(observed):
                dist, _ = cKDTree(observed).query(
                    g["points"].astype(np.float64),
                    k=1,
                    distance_upper_bound=config.visibility_radius_m,
                )
                keep = np.isfinite(dist)
            else:
                keep[:] = False
        return cls(
            points=g["points"][keep].astype(np.float64),
            approach=g["approach"][keep].astype(np.float64),
            opening=g["opening"][keep].astype(np.float64),
            object_index=g["object_index"][keep].astype(np.int64),
            num_scene=sample.num_grasps,
        )


def observed_points(sample: SceneSample) -> np.ndarray:
    """(N_obs, 3) float64: the view's observed ground and object points (no added label points)."""
    mask = np.isin(sample.point_source, _OBSERVED_SOURCES)
    return sample.points_world[mask].astype(np.float64)


def match_labels(
    labels: LabelGrasps,
    predicted: GraspSet,
    check: GraspCheck,
    config: RahpConfig,
) -> np.ndarray:
    """The best confidence of a positive prediction that finds each label.

    Args:
        labels: L label grasps.
        predicted: P predicted grasps (world/scene frame).
        check: their checks (P,).
        config: the tolerances.

    Returns:
        (L,) the largest ``category_prob`` among the positive predictions within all the
        tolerances of each label, ``-inf`` where none is.
    """
    best = np.full(len(labels), -np.inf)
    pos = np.flatnonzero(check.positive)
    if not len(labels) or not len(pos):
        return best
    tree = cKDTree(predicted.points[pos])
    near = tree.query_ball_point(labels.points, r=config.position_tol_m)
    li = np.repeat(np.arange(len(labels)), [len(n) for n in near])
    if not len(li):
        return best
    pj = pos[np.concatenate([np.asarray(n, dtype=np.int64) for n in near])]
    cos_n = np.sum(labels.approach[li] * predicted.approach[pj], axis=1)
    cos_r = np.abs(np.sum(labels.opening[li] * predicted.opening[pj], axis=1))
    ok = (cos_n >= np.cos(np.radians(config.approach_tol_deg)) - 1e-12) & (
        cos_r >= np.cos(np.radians(config.opening_tol_deg)) - 1e-12
    )
    if config.same_object:
        ok &= check.object_index[pj] == labels.object_index[li]
    np.maximum.at(best, li[ok], predicted.category_prob[pj[ok]])
    return best


# --------------------------------------------------------------------------------------------
# the sweep


@dataclass(frozen=True, eq=False)
class PrCurve:
    """Precision and recall over the confidence thresholds, highest threshold first.

    Attributes:
        thresholds: (T,) the distinct prediction confidences, descending.
        precision: (T,) precision of the predictions with confidence >= threshold.
        recall: (T,) fraction of the labels found at that threshold (NaN without labels).
        num_predictions: (T,) predictions with confidence >= threshold.
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    num_predictions: np.ndarray

    def recall_at_precision(self, target: float) -> tuple[float, float | None, float]:
        """(recall, threshold, precision) at the best threshold whose precision >= target.

        The largest recall among those thresholds, at the lowest threshold that gives it;
        (0, None, NaN) when no threshold reaches the target.
        """
        feasible = np.flatnonzero(self.precision >= target - 1e-12)
        if not np.all(np.isfinite(self.recall)):
            return float("nan"), None, float("nan")  # no labels
        if not len(feasible):
            return 0.0, None, float("nan")
        k = feasible[np.argmax(self.recall[feasible] + 1e-12 * feasible)]  # ties: lowest t
        return float(self.recall[k]), float(self.thresholds[k]), float(self.precision[k])

    def average_precision(self) -> float:
        """sum_i (recall_i - recall_{i-1}) precision_i, recall_0 = 0 (step area)."""
        if not np.all(np.isfinite(self.recall)):
            return float("nan")  # no labels
        steps = np.diff(np.concatenate([[0.0], self.recall]))
        return float(np.sum(steps * self.precision))


def pr_curve(confidence: np.ndarray, positive: np.ndarray, label_confidence: np.ndarray) -> PrCurve:
    """The pooled precision-recall curve.

    Args:
        confidence: (P,) confidences of all predictions of all views.
        positive: (P,) whether each prediction checked positive.
        label_confidence: (L,) per label, the best confidence of a positive prediction that
            finds it (``-inf``: never found); L = all labels of all views.

    Returns:
        The curve at every distinct confidence (a threshold t keeps confidence >= t).
    """
    conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
    pos = np.asarray(positive, dtype=bool).reshape(-1)
    lab = np.asarray(label_confidence, dtype=np.float64).reshape(-1)
    if conf.shape != pos.shape:
        raise EvaluationError(f"confidence {conf.shape} and positive {pos.shape} differ")
    if not np.all(np.isfinite(conf)):
        raise EvaluationError("prediction confidences must be finite")
    order = np.argsort(-conf, kind="stable")
    conf, pos = conf[order], pos[order]
    thresholds, first = np.unique(-conf, return_index=True)
    thresholds = -thresholds  # descending
    # predictions with confidence >= t: up to the last index of t's tie group
    last = np.concatenate([first[1:], [len(conf)]]) - 1
    n_pred = last + 1
    n_pos = np.cumsum(pos)[last] if len(conf) else np.zeros(0, dtype=np.int64)
    precision = n_pos / np.maximum(n_pred, 1)
    if len(lab):
        found_sorted = np.sort(lab)
        found = len(lab) - np.searchsorted(found_sorted, thresholds, side="left")
        recall = found / len(lab)
    else:
        recall = np.full(len(thresholds), np.nan)
    return PrCurve(thresholds, precision.astype(np.float64), recall, n_pred.astype(np.int64))


# --------------------------------------------------------------------------------------------
# per view


@dataclass(frozen=True, eq=False)
class ViewRecord:
    """One evaluated view.

    Attributes:
        scene_id, view_index: the sample.
        seconds: wall-clock time of the planner call.
        check_seconds: time of the analytic check and the matching.
        error: the planner's failure, or None.
        num_input_points: points the planner saw.
        num_returned: grasps the planner returned (before ``max_grasps``).
        confidence: (P,) confidences of the checked predictions.
        outcome: (P,) int8 :class:`Outcome` of each.
        label_confidence: (L,) best confidence of a positive match per label (-inf: none).
        label_object: (L,) object index of each label.
        num_scene_labels: label grasps of the whole scene.
    """

    scene_id: str
    view_index: int
    seconds: float
    check_seconds: float
    error: str | None
    num_input_points: int
    num_returned: int
    confidence: np.ndarray
    outcome: np.ndarray
    label_confidence: np.ndarray
    label_object: np.ndarray
    num_scene_labels: int

    @property
    def key(self) -> tuple[str, int]:
        return self.scene_id, self.view_index

    @property
    def positive(self) -> np.ndarray:
        return self.outcome == Outcome.POSITIVE

    def to_json(self) -> dict[str, Any]:
        return {
            "scene_id": self.scene_id,
            "view_index": self.view_index,
            "seconds": self.seconds,
            "check_seconds": self.check_seconds,
            "error": self.error,
            "num_input_points": self.num_input_points,
            "num_returned": self.num_returned,
            "confidence": self.confidence.tolist(),
            "outcome": self.outcome.tolist(),
            "label_confidence": [None if not np.isfinite(c) else c for c in self.label_confidence],
            "label_object": self.label_object.tolist(),
            "num_scene_labels": self.num_scene_labels,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ViewRecord:
        try:
            return cls(
                scene_id=str(data["scene_id"]),
                view_index=int(data["view_index"]),
                seconds=float(data["seconds"]),
                check_seconds=float(data["check_seconds"]),
                error=data["error"],
                num_input_points=int(data["num_input_points"]),
                num_returned=int(data["num_returned"]),
                confidence=np.asarray(data["confidence"], dtype=np.float64).reshape(-1),
                outcome=np.asarray(data["outcome"], dtype=np.int8).reshape(-1),
                label_confidence=np.array(
                    [-np.inf if c is None else float(c) for c in data["label_confidence"]],
                    dtype=np.float64,
                ),
                label_object=np.asarray(data["label_object"], dtype=np.int64).reshape(-1),
                num_scene_labels=int(data["num_scene_labels"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise EvaluationError(f"malformed RAHP view record: {exc}") from exc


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
    planner: GraspPlanner, sample: SceneSample, builder: SceneBuilder, config: RahpConfig
) -> ViewRecord:
    """Run the planner on one view, check its grasps and match them to the view's labels."""
    observation = planner_input(sample, config)
    result = call_planner(planner, observation)
    grasps = result.grasps
    num_returned = len(grasps)
    if config.max_grasps is not None and len(grasps) > config.max_grasps:
        order = np.argsort(-grasps.category_prob, kind="stable")[: int(config.max_grasps)]
        grasps = grasps[np.sort(order)]  # type: ignore[assignment]
    t0 = time.perf_counter()
    if grasps.frame not in ("scene", "world"):
        raise EvaluationError(
            f"planner {planner_name(planner)} returned grasps in frame {grasps.frame!r}; "
            "RAHP needs the scene frame"
        )
    check = builder.checker(sample).check(grasps)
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
# results


@dataclass(frozen=True, eq=False)
class RahpResult:
    """RAHP of one planner over a set of views.

    Attributes:
        name: the planner's name.
        config: the configuration used.
        rahp: recall at ``config.target_precision`` (0 when never reached; NaN without labels).
        threshold: the confidence threshold that gives it (None when never reached).
        precision_at_rahp: the precision at that threshold.
        average_precision: step area under the curve (see the module docstring).
        curve: the pooled precision-recall curve.
        records: the per-view records.
    """

    name: str
    config: RahpConfig
    rahp: float
    threshold: float | None
    precision_at_rahp: float
    average_precision: float
    curve: PrCurve
    records: tuple[ViewRecord, ...] = field(repr=False)

    @classmethod
    def from_records(
        cls, records: Iterable[ViewRecord], config: RahpConfig, name: str = "planner"
    ) -> RahpResult:
        """Pool per-view records and sweep the threshold."""
        records = tuple(records)
        conf = np.concatenate([r.confidence for r in records]) if records else np.zeros(0)
        pos = np.concatenate([r.positive for r in records]) if records else np.zeros(0, bool)
        lab = np.concatenate([r.label_confidence for r in records]) if records else np.zeros(0)
        curve = pr_curve(conf, pos, lab)
        rahp, threshold, precision = curve.recall_at_precision(config.target_precision)
        ap = curve.average_precision()
        if not len(lab):
            log.warning("RAHP of %s: the views hold no label grasps; recall is undefined", name)
            rahp, ap = float("nan"), float("nan")
        return cls(name, config, rahp, threshold, precision, ap, curve, records)

    # ------------------------------------------------------------------ summaries
    @property
    def num_views(self) -> int:
        return len(self.records)

    @property
    def num_scenes(self) -> int:
        return len({r.scene_id for r in self.records})

    @property
    def num_labels(self) -> int:
        return int(sum(len(r.label_confidence) for r in self.records))

    @property
    def num_predictions(self) -> int:
        return int(sum(len(r.confidence) for r in self.records))

    @property
    def num_positive(self) -> int:
        return int(sum(int(r.positive.sum()) for r in self.records))

    @property
    def seconds_per_view(self) -> float:
        """Median wall-clock seconds of one planner call."""
        return float(np.median([r.seconds for r in self.records])) if self.records else np.nan

    def outcome_counts(self) -> dict[str, int]:
        out = np.concatenate([r.outcome for r in self.records]) if self.records else np.zeros(0)
        return {o.name.lower(): int(np.sum(out == o)) for o in Outcome}

    def metrics(self) -> dict[str, float]:
        """Flat numbers for a Hydra sweep / a logger (``rahp`` is the one to maximise)."""
        return {
            "rahp": self.rahp,
            "rahp_threshold": np.nan if self.threshold is None else self.threshold,
            "rahp_precision": self.precision_at_rahp,
            "average_precision": self.average_precision,
            "seconds_per_view": self.seconds_per_view,
            "num_views": float(self.num_views),
            "num_scenes": float(self.num_scenes),
            "num_labels": float(self.num_labels),
            "num_predictions": float(self.num_predictions),
            "num_positive": float(self.num_positive),
            "final_recall": float(self.curve.recall[-1]) if len(self.curve.recall) else np.nan,
        }

    def to_json(self, curve_points: int | None = 500, views: bool = True) -> dict[str, Any]:
        """A JSON-able summary: metrics, config, the curve (decimated to ``curve_points``
        thresholds, None: all) and per-view summaries."""
        c = self.curve
        idx = np.arange(len(c.thresholds))
        if curve_points is not None and len(idx) > curve_points:
            idx = np.unique(np.linspace(0, len(idx) - 1, int(curve_points)).round().astype(int))
        out: dict[str, Any] = {
            "name": self.name,
            "metrics": {k: _finite_or_none(v) for k, v in self.metrics().items()},
            "threshold": self.threshold,
            "target_precision": self.config.target_precision,
            "config": asdict(self.config),
            "outcome_counts": self.outcome_counts(),
            "failed_views": [list(r.key) for r in self.records if r.error is not None],
            "curve": {
                "thresholds": c.thresholds[idx].tolist(),
                "precision": c.precision[idx].tolist(),
                "recall": [_finite_or_none(v) for v in c.recall[idx]],
                "num_predictions": c.num_predictions[idx].tolist(),
            },
        }
        if views:
            out["views"] = [
                {
                    "scene_id": r.scene_id,
                    "view_index": r.view_index,
                    "seconds": r.seconds,
                    "check_seconds": r.check_seconds,
                    "num_predictions": int(len(r.confidence)),
                    "num_positive": int(r.positive.sum()),
                    "num_labels": int(len(r.label_confidence)),
                    "num_found": int(np.isfinite(r.label_confidence).sum()),
                    "error": r.error,
                }
                for r in self.records
            ]
        return out


def _finite_or_none(value: float) -> float | None:
    return float(value) if value is not None and np.isfinite(value) else None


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

    Raises:
        EvaluationError: on an inconsistent set-up or a records file of other settings.
    """
    config = config or RahpConfig()
    if not isinstance(config, RahpConfig):
        raise EvaluationError(f"config must be a RahpConfig, got {type(config).__name__}")
    if gripper is not None and not isinstance(gripper, GripperSpec):
        raise EvaluationError(f"gripper must be a GripperSpec, got {type(gripper).__name__}")
    name = name or planner_name(planner)
    if isinstance(object_set, SceneBuilder):
        builder = object_set
    else:
        if gripper is None:
            raise EvaluationError("evaluate_rahp needs the dataset's gripper with an object set")
        builder = SceneBuilder(object_set, gripper, check_config)
    done: dict[tuple[str, int], ViewRecord] = {}
    writer = None
    if records_path is not None:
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
    records: list[ViewRecord] = []
    t_start = time.perf_counter()
    bar = tqdm(
        total=total if max_views is None or total is None else min(total, max_views),
        desc=f"RAHP {name}",
        unit="view",
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        for sample in samples:
            if max_views is not None and len(records) >= max_views:
                break
            key = (sample.scene_id, sample.view_index)
            if key in done:
                records.append(done[key])
                bar.update()
                continue
            record = evaluate_view(planner, sample, builder, config)
            records.append(record)
            if writer is not None:
                writer.write(json.dumps(record.to_json()) + "\n")
                writer.flush()
            bar.update()
            bar.set_postfix(
                positive=int(sum(int(r.positive.sum()) for r in records)),
                found=int(sum(int(np.isfinite(r.label_confidence).sum()) for r in records)),
                refresh=False,
            )
            if log.isEnabledFor(logging.DEBUG):
                log.debug(
                    "RAHP %s view %d %s: %d grasps (%d positive), %d/%d labels found, "
                    "planner %.3f s, check %.2f s, %.0f s so far",
                    name,
                    len(records),
                    sample.key,
                    len(record.confidence),
                    int(record.positive.sum()),
                    int(np.isfinite(record.label_confidence).sum()),
                    len(record.label_confidence),
                    record.seconds,
                    record.check_seconds,
                    time.perf_counter() - t_start,
                )
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    result = RahpResult.from_records(records, config, name)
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
    return result


def _header(config: RahpConfig, name: str) -> dict[str, Any]:
    return {
        "format": RECORDS_FORMAT,
        "version": RECORDS_VERSION,
        "planner": name,
        "config": config.record_fingerprint(),
    }


def _drop_partial_last_line(path: Path) -> None:
    """Cut a last line that a killed run left without its newline: the next record appended
    would be glued to it and lost too (that view, or the header, is written again)."""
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
    consecutive), at most ``max_views``."""
    from graspnet2.data.shards import iter_shard, load_manifest

    manifest = load_manifest(dataset_dir)
    count = 0
    for shard in manifest.shards.get(split, ()):
        for sample in iter_shard(shard.path):
            if max_views is not None and count >= max_views:
                return
            count += 1
            yield sample


# --------------------------------------------------------------------------------------------
# figure


def plot_pr_curves(
    results: dict[str, RahpResult], path: str | Path, title: str = "Recall at high precision"
) -> Path:
    """Precision against recall of each planner, its RAHP point marked; a PNG at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    target = None
    for label, result in results.items():
        c = result.curve
        if not len(c.thresholds) or not np.all(np.isfinite(c.recall)):
            continue
        reached = (
            f"RAHP {result.rahp:.3f}"
            if result.threshold is not None
            else f"{100 * result.config.target_precision:g} % never reached"
        )
        (line,) = ax.step(
            c.recall,
            c.precision,
            where="post",
            label=f"{label} (AP {result.average_precision:.3f}, {reached})",
        )
        target = result.config.target_precision
        if result.threshold is not None:
            ax.plot(
                [result.rahp],
                [result.precision_at_rahp],
                "o",
                color=line.get_color(),
                label=f"{label}: RAHP at t = {result.threshold:.3f}",
            )
    if target is not None:
        ax.axhline(target, color="grey", linestyle="--", linewidth=0.8, label="target precision")
    ax.set_xlabel("recall of label grasps")
    ax.set_ylabel("precision (Q_c > 0, collision-free)")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.02)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
