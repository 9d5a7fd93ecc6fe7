"""The grasp head (paper V): two 1-D convolutions to 9 channels, split into typed outputs."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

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
    """

    score: torch.Tensor
    category_logits: torch.Tensor
    normal: torch.Tensor
    rotation: torch.Tensor
    rotation_projected: torch.Tensor

    @property
    def category_prob(self) -> torch.Tensor:
        """(B, N) probability of the "grasp" category, P_category (softmax channel 1)."""
        return torch.softmax(self.category_logits, dim=-1)[..., 1]

    def to(self, *args, **kwargs) -> GraspNetOutput:
        """The same output with every tensor moved/cast (lets Lightning move predictions)."""
        return type(self)(
            **{f.name: getattr(self, f.name).to(*args, **kwargs) for f in dataclasses.fields(self)}
        )

    @property
    def num_points(self) -> int:
        return int(self.score.shape[1])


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
        self.out = nn.Linear(spec.hidden, HEAD_CHANNELS)

    def forward(self, features: torch.Tensor) -> GraspNetOutput:
        """(B, N, C) features -> :class:`GraspNetOutput`."""
        hidden = train_ops.dropout(self.hidden(features), self.spec.dropout, self.training)
        raw = self.out(hidden)  # (B, N, 9)
        normal = F.normalize(raw[..., 3:6], dim=-1)
        rotation = F.normalize(raw[..., 6:9], dim=-1)
        return GraspNetOutput(
            score=torch.sigmoid(raw[..., 0]),
            category_logits=raw[..., 1:3],
            normal=normal,
            rotation=rotation,
            rotation_projected=project_orthogonal(rotation, normal),
        )
