"""RAHP's per-view records and the result pooled over them (recall at high precision, AP)."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.judges.analytic import Outcome
from graspnet2.eval.rahp.matching import (
    RahpConfig,
)
from graspnet2.eval.rahp.pr_curve import PrCurve, pr_curve
from graspnet2.eval.rahp.views import ViewPredictions, top_k_curve, view_metrics

#: grasps kept per view for the top-k curve of :meth:`RahpResult.to_json`
TOP_K = (1, 2, 3, 5, 10, 20, 50)

log = logging.getLogger(__name__)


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
        """(scene_id, view_index): the sample the record is of."""
        return self.scene_id, self.view_index

    @property
    def positive(self) -> np.ndarray:
        """(P,) whether each checked prediction was judged positive."""
        return self.outcome == Outcome.POSITIVE

    def to_json(self) -> dict[str, Any]:
        """The JSON form (arrays as lists, a -inf label confidence as None)."""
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
        """The record that :meth:`to_json` wrote (None label confidences back to -inf)."""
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
        """The number of evaluated views."""
        return len(self.records)

    @property
    def num_scenes(self) -> int:
        """The number of distinct scenes among the views."""
        return len({r.scene_id for r in self.records})

    @property
    def num_labels(self) -> int:
        """The number of label grasps over all views (the denominator of recall)."""
        return int(sum(len(r.label_confidence) for r in self.records))

    @property
    def num_predictions(self) -> int:
        """The number of checked predictions over all views."""
        return int(sum(len(r.confidence) for r in self.records))

    @property
    def num_positive(self) -> int:
        """The number of predictions judged positive over all views."""
        return int(sum(int(r.positive.sum()) for r in self.records))

    @property
    def seconds_per_view(self) -> float:
        """Median wall-clock seconds of one planner call."""
        return float(np.median([r.seconds for r in self.records])) if self.records else np.nan

    @property
    def views(self) -> list[ViewPredictions]:
        """Each view's confidences, verdicts and label matches (:mod:`.views`)."""
        return [ViewPredictions(r.confidence, r.positive, r.label_confidence) for r in self.records]

    def view_metrics(self, targets: tuple[float, ...] | None = None) -> dict[str, float]:
        """The view-averaged readings (:func:`graspnet2.eval.rahp.views.view_metrics`) at
        ``targets`` (default: the config's target precision); None is NaN.
        """
        targets = targets or (self.config.target_precision,)
        return {
            k: np.nan if v is None else float(v)
            for k, v in view_metrics(self.views, targets).items()
        }

    def outcome_counts(self) -> dict[str, int]:
        """How many predictions of all views ended in each :class:`Outcome` (lower-case names)."""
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
            **self.view_metrics(),
        }

    def to_json(self, curve_points: int | None = 500, views: bool = True) -> dict[str, Any]:
        """A JSON-able summary: metrics, config, the curve (decimated to ``curve_points``
        thresholds, None: all) and per-view summaries.
        """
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
            # recall at the target against the grasps kept per view (Fig. 6's x-axis)
            "top_k": top_k_curve(self.views, TOP_K, self.config.target_precision),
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
