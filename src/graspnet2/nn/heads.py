"""The grasp head (paper V): two 1-D convolutions to 9 channels, split into typed outputs."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from graspnet2.geometry.tangent import HELPER_SWITCH
from graspnet2.nn import train_ops
from graspnet2.nn.config import HeadSpec
from graspnet2.nn.modules import SharedMLP

#: Channels of the head's last convolution: score 1, category 2, normal 3, rotation 3.
HEAD_CHANNELS = 9


@dataclass(frozen=True, eq=False)
class GraspNetOutput:
    """Per-point predictions, all in the network's (scaled, centred) frame.

    Attributes:
        score: (B, N) predicted grasp quality in [0, 1] (a sigmoid), P_score of eq. 5.
        category_logits: (B, N, 2) logits of "no grasp" / "grasp"; see :attr:`category_prob`.
        normal: (B, N, 3) unit approach vector n, P_normal of eq. 7.
        rotation: (B, N, 3) unit opening vector r as predicted, P_rotation of eq. 8.
        rotation_projected: (B, N, 3) ``rotation`` projected onto the plane orthogonal to the
            predicted ``normal`` and renormalised: the opening vector of a valid grasp frame.
            (Eq. 8 projects onto the plane of the *label* normal; that is the loss's job.) Zero
            where the prediction is parallel to the normal.
        rotation_bin_logits: (B, N, K) logits of the rotation bins about n when the head
            classifies them (``HeadSpec.rotation_bins``); ``rotation`` is then the centre of the
            most likely bin in the predicted normal's tangent frame. None for the regressed r.
    """

    score: torch.Tensor
    category_logits: torch.Tensor
    normal: torch.Tensor
    rotation: torch.Tensor
    rotation_projected: torch.Tensor
    rotation_bin_logits: torch.Tensor | None = None

    @property
    def category_prob(self) -> torch.Tensor:
        """(B, N) probability of the "grasp" category, P_category (softmax channel 1)."""
        return torch.softmax(self.category_logits, dim=-1)[..., 1]

    def to(self, *args: Any, **kwargs: Any) -> GraspNetOutput:
        """The same output with every tensor moved/cast (lets Lightning move predictions)."""
        # field name -> tensor or None, as the fields declare (mypy cannot match names to types)
        moved: dict[str, Any] = {
            f.name: None
            if getattr(self, f.name) is None
            else getattr(self, f.name).to(*args, **kwargs)
            for f in dataclasses.fields(self)
        }
        return type(self)(**moved)

    @property
    def num_points(self) -> int:
        """N, the number of points each output has a prediction for."""
        return int(self.score.shape[1])


def rotation_confidence(output: Any) -> torch.Tensor:
    """(B, N) the network's probability that its opening vector is a valid one: the sigmoid of
    the chosen (most likely) bin's logit, since the bins are trained as yes/no labels
    (``LossConfig.rotation_bins_loss="bce"``); ones for a regressed r, which gives no estimate.

    Takes any output with ``score`` and maybe ``rotation_bin_logits`` (stand-in networks too).
    """
    logits = getattr(output, "rotation_bin_logits", None)
    if logits is None:
        return torch.ones_like(output.score)
    return torch.sigmoid(logits.float().amax(dim=-1))


def project_orthogonal(vectors: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """Unit projections of ``vectors`` onto the planes orthogonal to unit ``normals`` (..., 3)."""
    projected = vectors - (vectors * normals).sum(-1, keepdim=True) * normals
    return F.normalize(projected, dim=-1)


class GraspHead(nn.Module):
    """Conv1d(C -> hidden) + BatchNorm + ReLU + dropout, then Conv1d(hidden -> 9) with bias.

    Both convolutions are point-wise (kernel 1), written as ``Linear`` on channels-last features.

    Args:
        in_channels: backbone feature channels (128 for the paper).
        spec: the hidden width and dropout.
    """

    def __init__(self, in_channels: int, spec: HeadSpec) -> None:
        super().__init__()
        self.spec = spec
        self.hidden = SharedMLP(in_channels, [spec.hidden])
        bins = spec.rotation_bins
        # score 1, category 2, normal 3, then the rotation: 3 (regressed) or K bin logits
        self.out = nn.Linear(spec.hidden, HEAD_CHANNELS if bins is None else 6 + bins)

    def forward(self, features: torch.Tensor) -> GraspNetOutput:
        """(B, N, C) features -> :class:`GraspNetOutput`."""
        hidden = train_ops.dropout(self.hidden(features), self.spec.dropout, self.training)
        raw = self.out(hidden)  # (B, N, 9) or (B, N, 6 + K)
        normal = F.normalize(raw[..., 3:6], dim=-1)
        logits = None
        if self.spec.rotation_bins is None:
            rotation = F.normalize(raw[..., 6:9], dim=-1)
            projected = project_orthogonal(rotation, normal)
        else:
            logits = raw[..., 6:]
            rotation = bin_centre_openings(normal, logits.argmax(-1), self.spec.rotation_bins)
            projected = rotation  # already orthogonal to the predicted normal
        return GraspNetOutput(
            score=torch.sigmoid(raw[..., 0]),
            category_logits=raw[..., 1:3],
            normal=normal,
            rotation=rotation,
            rotation_projected=projected,
            rotation_bin_logits=logits,
        )


def tangent_frames_torch(normals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(e1, e2) of (..., 3) unit normals: ``geometry/tangent.py``'s frame, in torch (the helper
    axis is x, or y where |n_x| >= 0.9), so that bins mean the labels' directions.
    """
    use_y = normals[..., 0].abs() >= HELPER_SWITCH
    helper = torch.zeros_like(normals)
    helper[..., 0] = (~use_y).to(normals.dtype)
    helper[..., 1] = use_y.to(normals.dtype)
    e1 = F.normalize(torch.linalg.cross(helper, normals, dim=-1), dim=-1)
    e2 = torch.linalg.cross(normals, e1, dim=-1)
    return e1, e2


def bin_centre_openings(normals: torch.Tensor, bins: torch.Tensor, num_bins: int) -> torch.Tensor:
    """(..., 3) opening vectors at the centres of ``bins`` (..., int) about unit ``normals``."""
    e1, e2 = tangent_frames_torch(normals)
    angle = (bins.to(normals.dtype) + 0.5) * (math.pi / num_bins)
    return torch.cos(angle)[..., None] * e1 + torch.sin(angle)[..., None] * e2
