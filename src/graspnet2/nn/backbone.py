"""The PointNet++ segmentation backbone, built from a declarative :class:`BackboneSpec`."""

from __future__ import annotations

import torch
from torch import nn

from graspnet2.nn.config import BackboneSpec
from graspnet2.nn.errors import NetworkError
from graspnet2.nn.modules import FeaturePropagation, SetAbstraction
from graspnet2.nn.neighbourhoods import Neighbourhoods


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

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None = None,
        neighbourhoods: Neighbourhoods | None = None,
    ) -> torch.Tensor:
        """Per-point features.

        Args:
            xyz: (B, N, 3) points in the scaled frame, N >= the first stage's npoint.
            features: (B, N, in_channels) extra input features, or None when in_channels is 0.
            neighbourhoods: every stage's indices computed beforehand for these points
                (:class:`graspnet2.nn.neighbourhoods.NeighbourhoodPlan`), or None to compute
                them here.

        Returns:
            (B, N, out_channels).

        Raises:
            NetworkError: on a wrong shape or too few points, or neighbourhoods that do not
                match the stages or the batch.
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
        n_sa, n_fp = len(self.sa), len(self.fp)
        if neighbourhoods is None:
            centroids, groups, neighbours = [None] * n_sa, [None] * n_sa, [None] * n_fp
        else:
            centroids, groups, neighbours = self._check(neighbourhoods, xyz)
        levels_xyz = [xyz]
        levels_features = [features]
        for i, stage in enumerate(self.sa):
            xyz, features = stage(xyz, features, centroids[i], groups[i])
            levels_xyz.append(xyz)
            levels_features.append(features)
        out = levels_features[-1]
        assert out is not None  # the last SA stage's output (a spec has at least one stage)
        for j, stage in enumerate(self.fp):
            fine = n_sa - j - 1
            out = stage(
                levels_xyz[fine], levels_xyz[fine + 1], levels_features[fine], out, neighbours[j]
            )
        return out

    def _check(self, hood: Neighbourhoods, xyz: torch.Tensor) -> tuple[list, list, list]:
        if len(hood.groups) != len(self.sa) or len(hood.neighbours) != len(self.fp):
            raise NetworkError(
                f"neighbourhoods for {len(hood.groups)} SA / {len(hood.neighbours)} FP stages, "
                f"the backbone has {len(self.sa)} / {len(self.fp)}"
            )
        for i, stage in enumerate(self.spec.sa):
            g = hood.groups[i]
            want = None if stage.group_all else (xyz.shape[0], stage.npoint, stage.nsample)
            if (None if g is None else tuple(g.shape)) != want:
                raise NetworkError(
                    f"neighbourhoods.groups[{i}] has shape "
                    f"{None if g is None else tuple(g.shape)}, expected {want}"
                )
            if g is not None and g.device != xyz.device:
                raise NetworkError(f"neighbourhoods are on {g.device}, the points on {xyz.device}")
        return list(hood.centroids), list(hood.groups), list(hood.neighbours)
