"""The multi-mask loss of paper V, eqs. 5-9: per-point terms, masked, normalised, weighted.

Every term is evaluated at every point and multiplied by its mask (``masks`` columns of
:mod:`graspnet2.data.schema`), so a point whose mask is 0 receives exactly zero gradient from
that term. The per-point values are finite everywhere (clamped logarithms, safe normalisation),
so a masked-out point with a degenerate prediction or an all-zero label cannot turn the loss
into NaN. Terms are computed in float32 whatever the input precision.

Normalisation (``LossConfig.normalization``):

* ``"points"`` (paper): each term is ``(1/M) sum_i term_i m_i`` with M = N, the number of input
  points of a sample, averaged over the batch, i.e. ``sum(term * m) / (B * N)``.
* ``"mask"`` (Contact-GraspNet style): ``sum(term * m) / max(sum(m), mask_floor)`` over the
  whole batch, the mean over supervised points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Protocol, runtime_checkable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_DIM,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_CATEGORY,
    MASK_DIM,
    MASK_NORMAL,
    MASK_ROTATION,
    MASK_SCORE,
)
from graspnet2.losses.errors import LossConfigError, LossInputError
from graspnet2.validation import checked, frozen_config

CATEGORY_LOSSES = ("squared_ll", "bce")
"""``"squared_ll"``: eq. 6 as printed, the squared log-likelihood; ``"bce"``: binary
cross-entropy from the logits (docs/training.md compares them)."""

NORMALIZATIONS = ("points", "mask")
#: The rotation term of a bin head: ``"bce"``, each bin a yes/no label (multi-label BCE), or
#: ``"valid_mass"``, -log of the softmax mass on the valid bins (the likelihood that the bin
#: inference picks is a valid one).
ROTATION_BIN_LOSSES = ("bce", "valid_mass")

TERMS = ("score", "category", "normal", "rotation")

_UNIT_EPS = 1e-8  # floor of a vector norm before dividing by it


# ------------------------------------------------------------------------------ configuration
@frozen_config(LossConfigError, prefix="weights.", coerce=True)
class LossWeights:
    """Weights of the four terms in the total (eq. 9 uses 1 for each).

    Attributes:
        score, category, normal, rotation: finite, >= 0.
    """

    score: float = checked(1.0, ge=0)
    category: float = checked(1.0, ge=0)
    normal: float = checked(1.0, ge=0)
    rotation: float = checked(1.0, ge=0)

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> LossWeights:
        """Weights from ``(score, category, normal, rotation)``.

        Raises:
            LossConfigError: unless there are exactly four numbers.
        """
        values = tuple(values)
        if len(values) != len(TERMS):
            raise LossConfigError(
                f"weights must be 4 numbers (score, category, normal, rotation), got {values!r}"
            )
        return cls(*values)

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(score, category, normal, rotation): the weights in the order of the loss terms."""
        return (self.score, self.category, self.normal, self.rotation)


@frozen_config(LossConfigError, coerce=True)
class LossConfig:
    """How the multi-mask loss is computed (conf/lit/default.yaml, docs/training.md).

    Attributes:
        category_loss: ``"bce"`` (default: binary cross-entropy from the logits) or
            ``"squared_ll"`` (eq. 6 as printed: ``(L ln P + (1 - L) ln(1 - P))^2`` with P clamped
            to ``[eps, 1 - eps]``).
        normalization: ``"points"`` (paper: divide by the number of points M) or ``"mask"``
            (divide by the mask sum, at least ``mask_floor``).
        weights: term weights in the total; a :class:`LossWeights`, four numbers
            ``(score, category, normal, rotation)`` or a mapping of those names.
        mask_floor: the smallest divisor of ``"mask"`` normalisation (> 0), so that a batch
            without supervised points gives 0, not NaN.
        eps: the clamp of P in ``"squared_ll"``, in (0, 0.5).
        category_pos_weight: weight of the positive (Q_b = 1) points in the category term
            (1: the paper). Positives are rare in cluttered scenes (a few per thousand
            category-masked points on random_urdfs), and with weight 1 a short run learns to
            predict "no grasp" everywhere; a weight near the negative/positive ratio balances it.
            A weight w multiplies the odds that BCE converges to by w, so ``category_prob`` is
            then no longer calibrated (docs/training.md).
        rotation_bins_loss: the rotation term of a bin head (:data:`ROTATION_BIN_LOSSES`):
            ``"bce"`` (default) scores every bin on its own, so with 1-2 valid bins of 12 a
            short run first learns "no bin" everywhere; ``"valid_mass"`` maximises the softmax
            probability of the valid bins together, which is what picking the best bin needs
            (a point with several valid bins is satisfied by any of them).

    Raises:
        LossConfigError: for an unknown option or a value out of range.
    """

    category_loss: str = checked("bce", choices=CATEGORY_LOSSES)
    normalization: str = checked("points", choices=NORMALIZATIONS)
    weights: LossWeights = field(default_factory=LossWeights)
    mask_floor: float = checked(1.0, gt=0)
    eps: float = checked(1e-6, gt=0, lt=0.5)
    category_pos_weight: float = checked(1.0, gt=0)
    rotation_bins_loss: str = checked("bce", choices=ROTATION_BIN_LOSSES)

    def __post_init__(self) -> None:
        weights = self.weights  # a mapping is built by frozen_config already
        if isinstance(weights, Sequence) and not isinstance(weights, str):
            object.__setattr__(self, "weights", LossWeights.from_sequence(weights))
        elif not isinstance(weights, LossWeights):
            raise LossConfigError(
                f"weights must be LossWeights, 4 numbers or a mapping, got {weights!r}"
            )


# ---------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class MultiMaskLoss:
    """The loss of one batch: scalar tensors.

    Attributes:
        total: ``sum_k weight_k * term_k`` (eq. 9), the value to minimise.
        score, category, normal, rotation: the unweighted terms (eqs. 5-8), normalised.
    """

    total: Tensor
    score: Tensor
    category: Tensor
    normal: Tensor
    rotation: Tensor

    def as_dict(self) -> dict[str, Tensor]:
        """``{"total": ..., "score": ..., ...}``, e.g. for logging."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@runtime_checkable
class GraspPrediction(Protocol):
    """What the loss reads from a network output (``graspnet2.nn.GraspNetOutput`` is one).

    Attributes:
        score: (B, N) predicted score in [0, 1].
        category_logits: (B, N, 2) logits of [no grasp, grasp].
        normal: (B, N, 3) predicted approach vector (unit; normalised again here).
        rotation: (B, N, 3) predicted opening vector, not projected.
    """

    score: Tensor
    category_logits: Tensor
    normal: Tensor
    rotation: Tensor


# ------------------------------------------------------------------------- per-point terms
def score_term(score: Tensor, label: Tensor) -> Tensor:
    """Eq. 5 per point: ``(P_score - L_score)^2``.

    Args:
        score: (B, N) predictions in [0, 1].
        label: (B, N) labels in [0, 1].

    Returns:
        (B, N) unmasked values.
    """
    return (score - label).square()


def category_term(
    logits: Tensor, label: Tensor, *, kind: str = "bce", eps: float = 1e-6, pos_weight: float = 1.0
) -> Tensor:
    """Eq. 6 per point, as printed (``"squared_ll"``) or as binary cross-entropy (``"bce"``).

    ``P = softmax(logits)[..., 1]``. Both variants take the log-probabilities from
    ``log_softmax`` (``ln(1 - P)`` is ``log_softmax[..., 0]`` exactly), so they are stable for
    large logits. ``"squared_ll"`` clamps P to ``[eps, 1 - eps]``: the term of a perfect
    prediction is ``ln(1 - eps)^2`` (1e-12 for the default eps), and a prediction beyond the
    clamp gets no gradient.

    Args:
        logits: (B, N, 2).
        label: (B, N) Q_b in {0, 1}.
        kind: one of :data:`CATEGORY_LOSSES`.
        eps: clamp of P for ``"squared_ll"``.
        pos_weight: multiplies the term at positive points (label 1).

    Returns:
        (B, N) unmasked values, >= 0.
    """
    log_p = F.log_softmax(logits, dim=-1)
    log_no, log_yes = log_p[..., 0], log_p[..., 1]
    weight = 1.0 + (pos_weight - 1.0) * label
    if kind == "bce":
        return -(label * log_yes + (1.0 - label) * log_no) * weight
    if kind == "squared_ll":
        low, high = math.log(eps), math.log1p(-eps)
        ll = label * log_yes.clamp(low, high) + (1.0 - label) * log_no.clamp(low, high)
        return ll.square() * weight
    raise LossConfigError(f"category loss must be one of {CATEGORY_LOSSES}, got {kind!r}")


def normal_term(normal: Tensor, label_normal: Tensor) -> Tensor:
    """Eq. 7 per point: ``1 - L_n . P_n / |P_n|`` (cosine distance, in [0, 2]).

    Args:
        normal: (B, N, 3) predictions (any non-zero length).
        label_normal: (B, N, 3) unit labels.

    Returns:
        (B, N) unmasked values.
    """
    return 1.0 - (label_normal * _unit(normal)).sum(-1)


def rotation_term(rotation: Tensor, label_rotation: Tensor, label_normal: Tensor) -> Tensor:
    """Eq. 8 per point: ``1 - (L_r . P_proj / |P_proj|)^2``, the same for r and -r.

    ``P_proj = P_r - (P_r . L_n) L_n`` is the prediction projected onto the plane orthogonal to
    the LABEL normal, so the component of P_r along L_n does not matter. A prediction parallel to
    L_n has ``P_proj = 0`` and gives 1 (with finite gradients).

    Args:
        rotation: (B, N, 3) predicted opening vectors (any length).
        label_rotation: (B, N, 3) unit labels, orthogonal to ``label_normal``.
        label_normal: (B, N, 3) unit labels.

    Returns:
        (B, N) unmasked values in [0, 1].
    """
    projected = rotation - (rotation * label_normal).sum(-1, keepdim=True) * label_normal
    cos = (label_rotation * _unit(projected)).sum(-1)
    return 1.0 - cos.square()


def rotation_bins_term(logits: Tensor, bin_masks: Tensor) -> Tensor:
    """The rotation term of a head that classifies bins: per point, the mean binary
    cross-entropy of its K bin logits against every bin that holds a valid rotation
    (multi-label; ``data/rotation_bins.py``). r and -r are one bin (the bins span pi).

    Args:
        logits: (B, N, K) bin logits.
        bin_masks: (B, N) int64 K-bit masks of the valid bins (0 where unlabelled).

    Returns:
        (B, N) unmasked values >= 0.
    """
    k = logits.shape[-1]
    bits = torch.arange(k, device=bin_masks.device)
    targets = ((bin_masks[..., None] >> bits) & 1).to(logits.dtype)
    return F.binary_cross_entropy_with_logits(logits, targets, reduction="none").mean(-1)


def rotation_bins_valid_mass_term(logits: Tensor, bin_masks: Tensor) -> Tensor:
    """The rotation term of a bin head as -log of the softmax probability of the valid bins
    together (``LossConfig.rotation_bins_loss="valid_mass"``).

    Args:
        logits: (B, N, K) bin logits.
        bin_masks: (B, N) int64 K-bit masks of the valid bins (0 where unlabelled).

    Returns:
        (B, N) values >= 0; 0 where no bin is valid (those points are masked out).
    """
    k = logits.shape[-1]
    bits = torch.arange(k, device=bin_masks.device)
    valid = ((bin_masks[..., None] >> bits) & 1).bool()
    log_p = F.log_softmax(logits, dim=-1).masked_fill(~valid, float("-inf"))
    mass = torch.logsumexp(log_p, dim=-1)
    # a point without a valid bin has mass log 0 = -inf: 0 there, never inf * 0 = NaN
    return torch.where(valid.any(-1), -mass, torch.zeros_like(mass))


# ------------------------------------------------------------------------------ the total
def multi_mask_loss(
    prediction: GraspPrediction,
    labels: Tensor,
    masks: Tensor,
    config: LossConfig | None = None,
    rotation_bins: Tensor | None = None,
) -> MultiMaskLoss:
    """The multi-mask loss of one batch (eqs. 5-9).

    Args:
        prediction: the network output (:class:`GraspPrediction`): score (B, N),
            category_logits (B, N, 2), normal (B, N, 3), rotation (B, N, 3).
        labels: (B, N, 8) ``[n, r, Q_b, score]`` (schema LABEL_* columns).
        masks: (B, N, 4) ``[m_normal, m_rotation, m_category, m_score]`` in {0, 1}.
        config: options (default :class:`LossConfig`).
        rotation_bins: (B, N) int64 bin masks (``SceneBatch.rotation_bins``): needed when the
            prediction classifies rotation bins (``rotation_bin_logits``), whose rotation term
            is then :func:`rotation_bins_term` instead of eq. 8.

    Returns:
        The weighted total and the four unweighted terms.

    Raises:
        LossInputError: when the shapes do not match, or a bin head has no bin targets.
    """
    config = config if config is not None else LossConfig()
    _check_shapes(prediction, labels, masks)
    labels = labels.float()
    masks = masks.float()
    per_point = {
        "score": score_term(prediction.score.float(), labels[..., LABEL_SCORE]),
        "category": category_term(
            prediction.category_logits.float(),
            labels[..., LABEL_CATEGORY],
            kind=config.category_loss,
            eps=config.eps,
            pos_weight=config.category_pos_weight,
        ),
        "normal": normal_term(prediction.normal.float(), labels[..., LABEL_NORMAL]),
        "rotation": _rotation_term(prediction, labels, rotation_bins, config.rotation_bins_loss),
    }
    mask_of = {
        "score": masks[..., MASK_SCORE],
        "category": masks[..., MASK_CATEGORY],
        "normal": masks[..., MASK_NORMAL],
        "rotation": masks[..., MASK_ROTATION],
    }
    terms = {
        name: _reduce(per_point[name], mask_of[name], config.normalization, config.mask_floor)
        for name in TERMS
    }
    weights = config.weights
    total = sum(getattr(weights, name) * terms[name] for name in TERMS)
    return MultiMaskLoss(total=total, **terms)


def _rotation_term(
    prediction: Any, labels: Tensor, rotation_bins: Tensor | None, bins_loss: str
) -> Tensor:
    logits = getattr(prediction, "rotation_bin_logits", None)
    if logits is None:
        return rotation_term(
            prediction.rotation.float(), labels[..., LABEL_ROTATION], labels[..., LABEL_NORMAL]
        )
    if rotation_bins is None:
        raise LossInputError(
            "the network classifies rotation bins (model.head.rotation_bins) but the batch has "
            "no bin targets: set data.config.preprocess.rotation_bins to the same K"
        )
    if tuple(rotation_bins.shape) != tuple(labels.shape[:2]):
        raise LossInputError(
            f"rotation_bins must be {tuple(labels.shape[:2])}, got {tuple(rotation_bins.shape)}"
        )
    if bins_loss == "valid_mass":
        return rotation_bins_valid_mass_term(logits.float(), rotation_bins)
    return rotation_bins_term(logits.float(), rotation_bins)


class MultiMaskLossFn(nn.Module):
    """:func:`multi_mask_loss` with its configuration, as a (parameter-free) module.

    Args:
        config: options (default :class:`LossConfig`).
    """

    def __init__(self, config: LossConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else LossConfig()

    def forward(
        self,
        prediction: GraspPrediction,
        labels: Tensor,
        masks: Tensor,
        rotation_bins: Tensor | None = None,
    ) -> MultiMaskLoss:
        """The masked loss terms and their weighted total (see :func:`multi_mask_loss`)."""
        return multi_mask_loss(prediction, labels, masks, self.config, rotation_bins)

    def extra_repr(self) -> str:
        """The options shown in the module's repr: category loss, normalisation and weights."""
        c = self.config
        return (
            f"category_loss={c.category_loss!r}, normalization={c.normalization!r}, "
            f"weights={c.weights.as_tuple()}"
        )


# ----------------------------------------------------------------------------------- helpers
def _unit(v: Tensor) -> Tensor:
    """``v / max(|v|, eps)`` along the last axis: finite values and gradients at v = 0."""
    return F.normalize(v, dim=-1, eps=_UNIT_EPS)


def _reduce(values: Tensor, mask: Tensor, normalization: str, floor: float) -> Tensor:
    masked = (values * mask).sum()
    if normalization == "points":
        return masked / values.numel()  # mean over the batch of (1/M) sum_i
    return masked / mask.sum().clamp_min(floor)


def _check_shapes(prediction: Any, labels: Tensor, masks: Tensor) -> None:
    if labels.ndim != 3 or labels.shape[-1] != LABEL_DIM:
        raise LossInputError(f"labels must be (B, N, {LABEL_DIM}), got {tuple(labels.shape)}")
    b, n = labels.shape[:2]
    expected = {
        "masks": (masks, (b, n, MASK_DIM)),
        "score": (prediction.score, (b, n)),
        "category_logits": (prediction.category_logits, (b, n, 2)),
        "normal": (prediction.normal, (b, n, 3)),
        "rotation": (prediction.rotation, (b, n, 3)),
    }
    for name, (tensor, shape) in expected.items():
        if tuple(tensor.shape) != shape:
            raise LossInputError(
                f"{name} must be {shape} for labels (B, N) = ({b}, {n}), got {tuple(tensor.shape)}"
            )
