"""The self-distillation term of :class:`~graspnet2.lit.config.DistillConfig`.

The teacher is a frozen copy of the network; its answer averaged over the tote's symmetries
(``nn/symmetries.py``) gives, per point, a probability for every rotation bin in the frame of
the teacher's mean normal. The student's bins are about its own normal, so the teacher's
probabilities are read at the student's bin centres (the same resampling the averaging uses)
before they become soft targets of the student's bin logits.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from graspnet2.data.schema import MASK_ROTATION
from graspnet2.lit.config import DistillConfig
from graspnet2.nn.symmetries import resampled_bins, symmetric_output


def freeze(teacher: nn.Module) -> nn.Module:
    """``teacher`` in eval mode (BatchNorm's running statistics, as at inference), no grads."""
    teacher.eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher


def distill_term(
    student: Any,
    teacher: nn.Module,
    points: Tensor,
    masks: Tensor,
    config: DistillConfig,
    neighbourhoods: object | None = None,
) -> Tensor:
    """The unweighted term: the mean binary cross-entropy of the student's bin logits against
    the teacher's averaged bin probabilities, over the points with a rotation label or an
    averaged P_category above ``config.min_teacher_prob`` (0 when there are none).

    Args:
        student: the student's GraspNetOutput for ``points`` (a bin head).
        teacher: the frozen network (:func:`freeze`).
        points: (B, N, 3) the batch's clouds.
        masks: (B, N, 4) the batch's masks (schema MASK_* columns).
        config: the settings.
        neighbourhoods: the batch's precomputed neighbourhoods (shared by every pass), or None.
    """
    logits = student.rotation_bin_logits
    if logits is None:
        raise ValueError("distillation needs a rotation-bin head (model=bins)")
    with torch.no_grad():
        averaged = symmetric_output(teacher, points, config.passes, neighbourhoods)
        eye = torch.eye(3, dtype=torch.float32, device=points.device)
        target = resampled_bins(averaged, eye, student.normal.detach().float())
        where = (masks[..., MASK_ROTATION] > 0) | (
            averaged.category_prob.float() > config.min_teacher_prob
        )
    if not where.any():
        return logits.sum() * 0.0  # keeps the graph (and DDP's gradient sync) whole
    bce = F.binary_cross_entropy_with_logits(logits.float(), target, reduction="none")
    return bce.mean(-1)[where].mean()
