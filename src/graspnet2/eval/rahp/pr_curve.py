"""Precision-recall curves of grasp predictions against the scene's labels (their figure:
:func:`graspnet2.vis.plots.plot_pr_curves`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspnet2.eval.errors import EvaluationError

if TYPE_CHECKING:
    pass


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
