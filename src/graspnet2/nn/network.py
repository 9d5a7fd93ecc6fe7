"""GraspNet: the PointNet++ backbone and the grasp head, points in, typed predictions out."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from graspnet2.nn.backbone import PointNet2Backbone
from graspnet2.nn.config import GraspNetConfig
from graspnet2.nn.errors import NetworkError
from graspnet2.nn.heads import GraspHead, GraspNetOutput
from graspnet2.nn.neighbourhoods import NeighbourhoodPlan, Neighbourhoods


class GraspNet(nn.Module):
    """The paper's network (V): PointNet++ segmentation backbone + two point-wise convolutions.

    A plain ``nn.Module``: no device placement, no labels, no loss (the LightningModule owns
    those). Indices of the PointNet++ ops are taken on the CPU fast path for CPU tensors and by
    the pure-torch path on a GPU (graspnet2.nn.pointnet2_ops).

    Args:
        config: the backbone stages and the head.
    """

    def __init__(self, config: GraspNetConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = PointNet2Backbone(config.backbone)
        self.head = GraspHead(self.backbone.out_channels, config.head)

    @classmethod
    def from_spec(cls, backbone: dict[str, Any], head: dict[str, Any] | None = None) -> GraspNet:
        """The network of a ``model`` node (conf/model/*.yaml): the backbone's SA/FP stage
        specs and the head as plain values, checked by :meth:`GraspNetConfig.from_plain` (a bad
        key or value is named by its path, ``model.backbone.sa[0].radius``).
        """
        values: dict[str, Any] = {"backbone": backbone}
        if head is not None:
            values["head"] = head
        return cls(GraspNetConfig.from_plain(values))

    @property
    def neighbourhood_plan(self) -> NeighbourhoodPlan:
        """What computes this network's :class:`Neighbourhoods` outside it (DataLoader workers)."""
        return NeighbourhoodPlan(self.config.backbone)

    def forward(
        self, points: torch.Tensor, neighbourhoods: Neighbourhoods | None = None
    ) -> GraspNetOutput:
        """Predict a grasp at every point.

        Args:
            points: (B, N, 3) float32 points in the scaled frame (centred, metres / M with
                M = 0.33, graspnet2.data.transforms), N >= the first SA stage's npoint
                (8192 in the paper).
            neighbourhoods: the stages' indices for these points, computed beforehand by
                :attr:`neighbourhood_plan` (training batches carry them), or None to compute
                them here.

        Returns:
            :class:`GraspNetOutput` with (B, N, ...) tensors.

        Raises:
            NetworkError: on a wrong shape or dtype.
        """
        if not points.is_floating_point():
            raise NetworkError(f"points must be floating point, got {points.dtype}")
        return self.head(self.backbone(points, neighbourhoods=neighbourhoods))


def count_parameters(module: nn.Module) -> int:
    """The number of trainable parameters (BatchNorm running statistics excluded)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
