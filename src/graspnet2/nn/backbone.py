"""The PointNet++ segmentation backbone, built from a declarative :class:`BackboneSpec`."""

from __future__ import annotations

import torch
from torch import nn

from graspnet2.nn.config import BackboneSpec
from graspnet2.nn.errors import NetworkError
from graspnet2.nn.modules import FeaturePropagation, SetAbstraction


class PointNet2Backbone(nn.Module):
    """SA levels down to a few points, FP levels back up to one feature per input point.

    With levels 0 (the input) .. L, SA stage i maps level i to level i + 1, and FP stage j maps
    level L - j to level L - j - 1, taking level L - j - 1's SA features as its skip input.

    Args:
        spec: the stages (e.g. ``GraspNetConfig.from_yaml("conf/model/paper.yaml").backbone``).
    """

    def __init__(self, spec: BackboneSpec) -> None:
        super().__init__()
        self.spec = spec
        channels = spec.level_channels()
        self.sa = nn.ModuleList(
            SetAbstraction(stage, channels[i]) for i, stage in enumerate(spec.sa)
        )
        fp = []
        known = channels[-1]
        for j, stage in enumerate(spec.fp):
            skip = channels[len(spec.sa) - j - 1]
            fp.append(FeaturePropagation(stage, known, skip))
            known = stage.out_channels
        self.fp = nn.ModuleList(fp)
        self.out_channels = spec.out_channels

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None = None) -> torch.Tensor:
        """Per-point features.

        Args:
            xyz: (B, N, 3) points in the scaled frame, N >= the first stage's npoint.
            features: (B, N, in_channels) extra input features, or None when in_channels is 0.

        Returns:
            (B, N, out_channels).

        Raises:
            NetworkError: on a wrong shape or too few points.
        """
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise NetworkError(f"points must have shape (B, N, 3), got {tuple(xyz.shape)}")
        if xyz.shape[1] < self.spec.min_points():
            raise NetworkError(
                f"the backbone needs at least {self.spec.min_points()} points, got {xyz.shape[1]}"
            )
        if (features is None) != (self.spec.in_channels == 0) or (
            features is not None and features.shape != (*xyz.shape[:2], self.spec.in_channels)
        ):
            raise NetworkError(
                f"features must be None or (B, N, {self.spec.in_channels}) to match "
                f"in_channels={self.spec.in_channels}, got "
                f"{None if features is None else tuple(features.shape)}"
            )
        levels_xyz = [xyz]
        levels_features = [features]
        for stage in self.sa:
            xyz, features = stage(xyz, features)
            levels_xyz.append(xyz)
            levels_features.append(features)
        out = levels_features[-1]
        depth = len(self.sa)
        for j, stage in enumerate(self.fp):
            fine = depth - j - 1
            out = stage(levels_xyz[fine], levels_xyz[fine + 1], levels_features[fine], out)
        return out
