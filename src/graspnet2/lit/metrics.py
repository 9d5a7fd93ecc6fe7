"""Masked evaluation metrics of grasp predictions: category, normal and rotation angles, score.

Each metric counts only the points whose corresponding mask is 1 (masks columns of
:mod:`graspnet2.data.schema`): category accuracy / precision / recall on ``m_category`` (at the
module's threshold, and precision / recall at the fixed :data:`REPORT_THRESHOLDS` so that one run
shows the precision-recall trade-off), the expected calibration error of ``P_category`` on
``m_category``, the normal angle on ``m_normal``, the rotation angle on ``m_rotation`` and the
score error on ``m_score``, and the precision of each cloud's 5 most confident labelled
points (:func:`top_k_precision`, the checkpoint-choosing grasp metric). The metrics are
torchmetrics objects, so Lightning accumulates them over an epoch and synchronises them across
processes.
"""

from __future__ import annotations

import math
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics import MeanMetric, Metric
from torchmetrics.classification import (
    BinaryAccuracy,
    BinaryCalibrationError,
    BinaryPrecision,
    BinaryRecall,
)

from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_CATEGORY,
    MASK_NORMAL,
    MASK_ROTATION,
    MASK_SCORE,
)
from graspnet2.nn.heads import rotation_confidence, tangent_frames_torch

_IGNORE = -1  # category target of points without m_category
_DEG = 180.0 / math.pi
# thresholds at which precision and recall are always reported (names end in _t30, _t50, ...)
REPORT_THRESHOLDS = (0.3, 0.5, 0.7, 0.9)
# equal-width bins of the expected calibration error (torchmetrics' default is 15)
ECE_BINS = 15
# top-k precision: the grasps a planner would execute are a view's few most confident ones
TOP_K = 5
# a predicted approach this far from the label's is not the labelled grasp (RAHP's tolerance)
TOP_K_MAX_NORMAL_DEG = 30.0


def _threshold_suffix(threshold: float) -> str:
    return f"t{round(100 * threshold):02d}"


def normal_angle_deg(normal: Tensor, label_normal: Tensor) -> Tensor:
    """Angle between predicted and label approach vectors, degrees in [0, 180].

    Args:
        normal: (..., 3) predictions (normalised here).
        label_normal: (..., 3) unit labels.

    Returns:
        (...) angles.
    """
    cos = (F.normalize(normal, dim=-1, eps=1e-8) * label_normal).sum(-1)
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0)))


def rotation_validity(
    rotation: Tensor, labels: Tensor, rotation_bins: Tensor, num_bins: int
) -> tuple[Tensor, Tensor]:
    """Whether each predicted opening vector lies in a valid rotation bin of its point.

    The angle of ``rotation`` about the LABEL normal (in its tangent frame, as the bin targets
    are measured) picks a bin of pi / K; it is valid when that bin's bit is set.

    Returns:
        valid (B, N) float {0, 1}, and counted (B, N) bool: the points with any valid bin.
    """
    normal = labels[..., LABEL_NORMAL]
    e1, e2 = tangent_frames_torch(normal)
    angle = torch.remainder(torch.atan2((rotation * e2).sum(-1), (rotation * e1).sum(-1)), math.pi)
    bins = (angle * num_bins / math.pi).long().clamp(0, num_bins - 1)
    valid = ((rotation_bins >> bins) & 1).to(rotation.dtype)
    return valid, rotation_bins != 0


def point_rankings(output: Any) -> dict[str, Tensor]:
    """(B, N) keys that order a cloud's points as ``PredictorConfig.rank_by`` orders grasps:
    ``category_prob`` (the checkpoint metric's order), ``score``, and ``confidence``
    (P_category x ``nn.heads.rotation_confidence``).
    """
    prob = torch.softmax(output.category_logits.float(), dim=-1)[..., 1]
    return {
        "category_prob": prob,
        "score": output.score.float(),
        "confidence": prob * rotation_confidence(output),
    }


def top_k_precision(
    prob: Tensor,
    output: Any,
    labels: Tensor,
    masks: Tensor,
    rotation_bins: Tensor | None = None,
    num_rotation_bins: int | None = None,
    k: int = TOP_K,
) -> tuple[Tensor, Tensor]:
    """Per cloud, the share of its ``k`` most confident labelled points that are right grasps.

    A grasp metric for choosing checkpoints, not a loss: among the points with ``m_category``
    (those the labels judged), the ``k`` with the highest P_category are right when labelled
    positive, with the predicted approach within 30 degrees of the label's and the predicted
    opening vector in a valid rotation bin (batches with bin targets) or, without bins, within
    30 degrees of the label's (r ~ -r).

    Args:
        prob: (B, N) what ranks the points, in [0, 1]: P_category for the checkpoint metric;
            the score or P_category x rotation confidence to judge the planner's rankings.
        output: the network output (``normal``, ``rotation_projected``).
        labels: (B, N, 8) schema labels.
        masks: (B, N, 4) schema masks.
        rotation_bins: (B, N) K-bit masks of the valid bins; None judges r by its angle.
        num_rotation_bins: K.
        k: points per cloud.

    Returns:
        precision (B,) in [0, 1], and counted (B,) bool: clouds with any labelled point.
    """
    supervised = masks[..., MASK_CATEGORY] > 0.5
    ranked = torch.where(supervised, prob, torch.full_like(prob, -1.0))
    kk = min(k, prob.shape[-1])
    _, top = ranked.topk(kk, dim=-1)  # (B, k)
    right = labels[..., LABEL_CATEGORY] > 0.5
    right &= normal_angle_deg(output.normal.float(), labels[..., LABEL_NORMAL]) <= (
        TOP_K_MAX_NORMAL_DEG
    )
    rotation = output.rotation_projected.float()
    if rotation_bins is not None and num_rotation_bins:
        valid, _ = rotation_validity(rotation, labels, rotation_bins, num_rotation_bins)
        right &= valid > 0.5
    else:
        right &= rotation_angle_deg(rotation, labels[..., LABEL_ROTATION]) <= TOP_K_MAX_NORMAL_DEG
    chosen = supervised.gather(-1, top)
    hits = (right.gather(-1, top) & chosen).sum(-1).to(prob.dtype)
    picked = chosen.sum(-1)
    return hits / picked.clamp(min=1).to(prob.dtype), picked > 0


def rotation_angle_deg(rotation: Tensor, label_rotation: Tensor) -> Tensor:
    """Angle between predicted and label opening vectors modulo r ~ -r, degrees in [0, 90].

    Args:
        rotation: (..., 3) predictions (normalised here).
        label_rotation: (..., 3) unit labels.

    Returns:
        (...) angles.
    """
    cos = (F.normalize(rotation, dim=-1, eps=1e-8) * label_rotation).sum(-1).abs()
    return torch.rad2deg(torch.acos(cos.clamp(0.0, 1.0)))


class GraspMetrics(nn.Module):
    """Masked metrics of a grasp network over an epoch (one instance per stage).

    The rotation angle is measured on ``rotation_projected`` (the opening vector a grasp would
    use: projected onto the plane of the PREDICTED normal), so it includes the effect of a
    wrong normal.

    Args:
        threshold: category probability above which a point counts as a grasp point.

    Attributes:
        metrics: ``name -> torchmetrics.Metric``, the names of :meth:`compute`.
    """

    NAMES = (
        "category_accuracy",
        "category_precision",
        "category_recall",
        "normal_angle_deg",
        "rotation_angle_deg",
        "rotation_valid",
        "score_mae",
        "category_ece",
        "top5_precision",
        "top5_precision_by_score",
        "top5_precision_by_confidence",
        *(
            f"category_{kind}_{_threshold_suffix(t)}"
            for t in REPORT_THRESHOLDS
            for kind in ("precision", "recall")
        ),
    )

    def __init__(self, threshold: float = 0.5) -> None:
        super().__init__()
        kw: dict[str, Any] = dict(threshold=threshold, ignore_index=_IGNORE)
        self.metrics = nn.ModuleDict(
            {
                "category_accuracy": BinaryAccuracy(**kw),
                "category_precision": BinaryPrecision(**kw),
                "category_recall": BinaryRecall(**kw),
                "normal_angle_deg": MeanMetric(),
                "rotation_angle_deg": MeanMetric(),
                # the share of predicted opening vectors in a valid rotation bin (batches with
                # rotation-bin targets only: NaN otherwise)
                "rotation_valid": MeanMetric(),
                "score_mae": MeanMetric(),
                # of each cloud's 5 most confident labelled points, the share that are right
                # grasps (top_k_precision): the checkpoint-choosing metric (conf/callbacks)
                "top5_precision": MeanMetric(),
                # the same 5 points ranked as PredictorConfig.rank_by="score" and "confidence"
                # rank grasps: which ranking the planner should use (docs/model_card.md)
                "top5_precision_by_score": MeanMetric(),
                "top5_precision_by_confidence": MeanMetric(),
                # |mean P - share of positives| per bin, weighted by the bin's share of points
                "category_ece": BinaryCalibrationError(
                    n_bins=ECE_BINS, norm="l1", ignore_index=_IGNORE
                ),
            }
        )
        for t in REPORT_THRESHOLDS:
            fixed: dict[str, Any] = dict(threshold=t, ignore_index=_IGNORE)
            self.metrics[f"category_precision_{_threshold_suffix(t)}"] = BinaryPrecision(**fixed)
            self.metrics[f"category_recall_{_threshold_suffix(t)}"] = BinaryRecall(**fixed)

    @torch.no_grad()
    def update(
        self,
        output: Any,
        labels: Tensor,
        masks: Tensor,
        rotation_bins: Tensor | None = None,
        num_rotation_bins: int | None = None,
    ) -> None:
        """Add one batch.

        Args:
            output: the network output (``graspnet2.nn.GraspNetOutput``): ``score`` (B, N),
                ``category_logits`` (B, N, 2), ``normal`` (B, N, 3), ``rotation_projected``
                (B, N, 3).
            labels: (B, N, 8) schema labels.
            masks: (B, N, 4) schema masks.
            rotation_bins: (B, N) int64 K-bit masks of the valid rotation bins
                (``SceneBatch.rotation_bins``), for ``rotation_valid``; None skips it.
            num_rotation_bins: K.
        """
        keys = point_rankings(output)
        prob = keys["category_prob"]
        supervised = masks[..., MASK_CATEGORY] > 0.5
        target = torch.where(
            supervised,
            labels[..., LABEL_CATEGORY].round().long(),
            torch.full_like(supervised, _IGNORE, dtype=torch.long),
        )
        for name in self.metrics:
            if name.startswith("category_"):
                self._metric(name).update(prob.reshape(-1), target.reshape(-1))
        self._metric("normal_angle_deg").update(
            normal_angle_deg(output.normal.float(), labels[..., LABEL_NORMAL]),
            masks[..., MASK_NORMAL],
        )
        self._metric("rotation_angle_deg").update(
            rotation_angle_deg(output.rotation_projected.float(), labels[..., LABEL_ROTATION]),
            masks[..., MASK_ROTATION],
        )
        if rotation_bins is not None and num_rotation_bins:
            valid, counted = rotation_validity(
                output.rotation_projected.float(), labels, rotation_bins, num_rotation_bins
            )
            self._metric("rotation_valid").update(valid, counted & (masks[..., MASK_ROTATION] > 0))
        self._metric("score_mae").update(
            (output.score.float() - labels[..., LABEL_SCORE]).abs(), masks[..., MASK_SCORE]
        )
        rankings = {
            "top5_precision": keys["category_prob"],
            "top5_precision_by_score": keys["score"],
            "top5_precision_by_confidence": keys["confidence"],
        }
        for name, key in rankings.items():
            precision, counted = top_k_precision(
                key, output, labels, masks, rotation_bins, num_rotation_bins, k=TOP_K
            )
            self._metric(name).update(precision, counted.to(precision.dtype))

    def compute(self) -> dict[str, Tensor]:
        """The metrics over everything added since the last reset (NaN where no point counted
        for an angle or the score).
        """
        return {name: self._metric(name).compute() for name in self.metrics}

    def reset(self) -> None:
        """Forget everything added, so that :meth:`compute` starts over."""
        for name in self.metrics:
            self._metric(name).reset()

    def _metric(self, name: str) -> Metric:
        # a ModuleDict entry is typed as any Module; every entry here is a torchmetrics Metric
        return cast(Metric, self.metrics[name])

    def items(self) -> list[tuple[str, Metric]]:
        """``(name, metric)`` pairs, for logging the metric objects themselves."""
        return list(self.metrics.items())  # type: ignore[arg-type]
