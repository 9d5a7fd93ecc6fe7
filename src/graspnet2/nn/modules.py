"""PointNet++ building blocks on channels-last tensors: shared MLP, set abstraction, propagation.

Every tensor is ``(B, N, C)`` (points along dim 1, channels last), so each shared MLP layer is a
single GEMM over all points and neighbourhoods; a 1x1 ``Conv2d`` on an NCHW ``(B, C, S, K)``
tensor computes the same but measured 10x slower on the CPU (docs/network.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from graspnet2.nn import pointnet2_ops as ops
from graspnet2.nn import train_ops
from graspnet2.nn.config import FPStageSpec, SAStageSpec

#: Layers with fewer input channels than this use the weight-gradient orientation of
#: :meth:`SharedMLP._layer` on the fast training path.
NARROW_INPUT = 8


class SharedMLP(nn.Module):
    """A point-wise MLP: per layer ``Linear`` (no bias) + ``BatchNorm1d`` + ReLU.

    ``Linear`` over the last dimension is a 1x1 convolution shared by every point; the bias is
    left out because BatchNorm's shift replaces it. In eval mode each BatchNorm is folded into
    its ``Linear`` (:func:`fold_batchnorm`) on the fly, so inference runs one ``addmm`` and an
    in-place ReLU per layer; training uses the unfused layers (batch statistics).

    Args:
        in_channels: C_in.
        widths: output widths l_1..l_d.
    """

    def __init__(self, in_channels: int, widths: Sequence[int]) -> None:
        super().__init__()
        channels = [in_channels, *widths]
        self.linears = nn.ModuleList(
            nn.Linear(c_in, c_out, bias=False)
            for c_in, c_out in zip(channels, channels[1:], strict=False)
        )
        self.norms = nn.ModuleList(nn.BatchNorm1d(c) for c in widths)
        self.in_channels = in_channels
        self.out_channels = channels[-1]

    # ModuleList entries are typed as any Module: these give the layer types they hold
    def _linear(self, i: int) -> nn.Linear:
        return cast(nn.Linear, self.linears[i])

    def _norm(self, i: int) -> nn.BatchNorm1d:
        return cast(nn.BatchNorm1d, self.norms[i])

    def _folded(self, i: int) -> bool:
        return not self.training and self._norm(i).track_running_stats

    def layer_affine(self, i: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The affine map that layer ``i`` applies before its activation.

        Returns:
            ``(weight (C_out, C_in), bias (C_out,))`` with the BatchNorm folded in, in eval mode;
            ``(weight, None)`` in training, where :meth:`activate` applies the BatchNorm.
        """
        if self._folded(i):
            return fold_batchnorm(self._linear(i).weight, self._norm(i))
        return self._linear(i).weight, None

    def activate(self, i: int, z: torch.Tensor) -> torch.Tensor:
        """Layer ``i``'s activation of its pre-activation ``z`` (M, C), see :meth:`layer_affine`."""
        if self._folded(i):
            return z.relu_()
        return F.relu(self.norms[i](z), inplace=True)  # BN backward needs its input only

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., C_in) -> (..., C_out)."""
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for i in range(len(self.linears)):
            x = self._layer(i, x)
        return x.view(*lead, x.shape[-1])

    def forward_preactivation(self, z: torch.Tensor) -> torch.Tensor:
        """The MLP from the first layer's pre-activation ``z`` (..., l_1) (bias included).

        For callers that compute the first affine map more cheaply themselves (see
        :class:`SetAbstraction` and :class:`FeaturePropagation`).
        """
        lead = z.shape[:-1]
        x = self.activate(0, z.reshape(-1, z.shape[-1]))
        for i in range(1, len(self.linears)):
            x = self._layer(i, x)
        return x.view(*lead, x.shape[-1])

    def forward_max(self, x: torch.Tensor, *, preactivation: bool = False) -> torch.Tensor:
        """The MLP on every row of each group, then the max over the group.

        Args:
            x: (..., K, C_in) groups of K rows, or with ``preactivation`` the first layer's
                pre-activations (..., K, l_1) (see :meth:`forward_preactivation`).
            preactivation: whether ``x`` is already the first layer's pre-activations.

        Returns:
            (..., C_out) = ``self(x).amax(-2)``. In training on the fast path
            (:mod:`graspnet2.nn.train_ops`) the last layer's ReLU runs after the max, which is
            the same (ReLU is monotone), and the max has the cheap backward of
            :func:`train_ops.max_over_neighbours`.
        """
        if not (self.training and train_ops.fast_training()):
            out = self.forward_preactivation(x) if preactivation else self(x)
            return out.amax(dim=-2)
        lead, group = x.shape[:-2], x.shape[-2]
        h = x.reshape(-1, x.shape[-1])
        last = len(self.linears) - 1
        if preactivation:
            start = 1
            z = h
            if last > 0:
                h = self.activate(0, h)
        else:
            start = 0
        for i in range(start, last):
            h = self._layer(i, h)
        if last >= start:
            z = torch.mm(h, self._linear(last).weight.t())
        pooled = train_ops.max_over_neighbours(self._norm(last)(z), group)
        return F.relu(pooled).view(*lead, pooled.shape[-1])

    def _layer(self, i: int, x: torch.Tensor) -> torch.Tensor:
        weight, bias = self.layer_affine(i)
        if bias is None and weight.shape[1] < NARROW_INPUT and train_ops.fast_training():
            # A few input channels (SA1's relative coordinates): with the transposed weight as
            # a contiguous operand, autograd takes the weight gradient as x.T @ grad
            # (3 x M x C_out), which MKL ran 6x faster than grad.T @ x here.
            return self.activate(i, torch.mm(x, weight.t().contiguous()))
        z = torch.mm(x, weight.t()) if bias is None else torch.addmm(bias, x, weight.t())
        return self.activate(i, z)


def fold_batchnorm(weight: torch.Tensor, norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight and bias of ``norm(x @ weight.T)`` as one affine map (eval statistics).

    Args:
        weight: (C_out, C_in) weight of a bias-free linear layer.
        norm: the BatchNorm of its C_out outputs, with running statistics.

    Returns:
        ``(weight', bias')`` with ``x @ weight'.T + bias' == norm.eval()(x @ weight.T)``.
    """
    # folded only in eval mode with running statistics (SharedMLP._folded), so they exist
    assert norm.running_var is not None and norm.running_mean is not None
    scale = torch.rsqrt(norm.running_var + norm.eps)
    shift = -norm.running_mean * scale
    if norm.affine:
        scale = scale * norm.weight
        shift = shift * norm.weight + norm.bias
    return weight * scale.unsqueeze(1), shift


class SetAbstraction(nn.Module):
    """A set abstraction level SA(K, r, [l_1..l_d]) (PointNet++, single scale grouping).

    K centroids by farthest point sampling, the ``nsample`` nearest points within ``radius`` of
    each (pointnet2_ops.ball_query), their coordinates relative to the centroid concatenated with
    their features, a shared MLP and a max-pool over each ball. A group-all stage (``npoint``
    None) pools the whole cloud into one feature at the origin, with absolute coordinates (as in
    PointNet++'s ``sample_and_group_all``).

    Args:
        spec: the stage.
        in_channels: feature channels of the input points (besides xyz).
    """

    def __init__(self, spec: SAStageSpec, in_channels: int) -> None:
        super().__init__()
        self.spec = spec
        self.in_channels = in_channels
        self.mlp = SharedMLP(3 + in_channels, spec.mlp)
        self.out_channels = self.mlp.out_channels

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None,
        centroid_idx: torch.Tensor | None = None,
        group_idx: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Abstract a level.

        Args:
            xyz: (B, N, 3) points, in the unit of the radius (the scaled frame).
            features: (B, N, C_in) or None when C_in is 0.
            centroid_idx: (B, npoint) FPS indices computed beforehand
                (graspnet2.nn.neighbourhoods), or None to compute them here.
            group_idx: (B, npoint, nsample) ball-query indices, or None to compute them here.

        Returns:
            ``(new_xyz (B, K, 3), new_features (B, K, C_out))``; K is 1 for group-all.
        """
        spec = self.spec
        if spec.group_all:
            new_xyz = xyz.new_zeros(xyz.shape[0], 1, 3)
            grouped = xyz.unsqueeze(1)  # (B, 1, N, 3)
            if features is not None:
                grouped = torch.cat([grouped, features.unsqueeze(1)], dim=-1)
            return new_xyz, self.mlp.forward_max(grouped)
        assert spec.npoint is not None and spec.radius is not None and spec.nsample is not None
        if centroid_idx is None:
            centroid_idx = ops.farthest_point_sample(xyz, spec.npoint)
        new_xyz = ops.gather_points(xyz, centroid_idx)
        if group_idx is None:
            group_idx = ops.ball_query(xyz, new_xyz, spec.radius, spec.nsample)
        if features is not None and self._preproject(xyz.shape[1]):
            # The first layer is affine: W [x_j - c; f_j] + b = W [x_j; f_j] - (W_xyz c - b).
            # Applying W to the N points before grouping instead of to the S*K grouped ones
            # gives the same pre-activations with a K-times smaller GEMM and no grouped concat.
            weight, bias = self.mlp.layer_affine(0)
            projected = F.linear(torch.cat([xyz, features], dim=-1), weight)  # (B, N, l_1)
            offset = F.linear(new_xyz, weight[:, :3], None if bias is None else -bias)
            z = ops.group_points(projected, group_idx).sub_(offset.unsqueeze(2))
            return new_xyz, self.mlp.forward_max(z, preactivation=True)
        grouped = ops.group_points(xyz, group_idx) - new_xyz.unsqueeze(2)
        if features is not None:
            grouped = torch.cat([grouped, ops.group_points(features, group_idx)], dim=-1)
        return new_xyz, self.mlp.forward_max(grouped)

    def _preproject(self, num_points: int) -> bool:
        """Whether projecting before grouping is cheaper: fewer points than grouped rows and a
        first layer no wider than its input.
        """
        spec = self.spec
        assert spec.npoint is not None and spec.nsample is not None
        return num_points <= spec.npoint * spec.nsample and spec.mlp[0] <= self.mlp.in_channels


class FeaturePropagation(nn.Module):
    """A feature propagation level FP(l_1..l_d) (PointNet++).

    Features of the coarse (known) level are interpolated at the fine (unknown) points from their
    3 nearest known points with inverse squared distance weights, concatenated with the fine
    level's own (skip) features, and passed through a shared MLP.

    Args:
        spec: the stage.
        known_channels: feature channels of the coarse level.
        skip_channels: feature channels of the fine level (0: none).
    """

    def __init__(self, spec: FPStageSpec, known_channels: int, skip_channels: int) -> None:
        super().__init__()
        self.spec = spec
        self.known_channels = known_channels
        self.skip_channels = skip_channels
        self.mlp = SharedMLP(known_channels + skip_channels, spec.mlp)
        self.out_channels = self.mlp.out_channels

    def forward(
        self,
        unknown_xyz: torch.Tensor,
        known_xyz: torch.Tensor,
        skip_features: torch.Tensor | None,
        known_features: torch.Tensor,
        idx: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Propagate features to the fine level.

        Args:
            unknown_xyz: (B, N, 3) fine points.
            known_xyz: (B, M, 3) coarse points.
            skip_features: (B, N, C_skip) or None when C_skip is 0.
            known_features: (B, M, C_known).
            idx: (B, N, k) 3-NN indices computed beforehand (graspnet2.nn.neighbourhoods), or
                None to compute them here.

        Returns:
            (B, N, C_out).
        """
        num_known = known_xyz.shape[1]
        if num_known == 1:  # a group-all level: the global feature everywhere
            idx = weight = None
        else:
            if idx is None:
                idx = ops.three_nn(unknown_xyz, known_xyz)
            weight = ops.interpolation_weights(unknown_xyz, known_xyz, idx)
        if self._preproject():
            return self.mlp.forward_preactivation(
                self._preprojected(unknown_xyz, skip_features, known_features, idx, weight)
            )
        if idx is None or weight is None:
            interpolated = known_features.expand(-1, unknown_xyz.shape[1], -1)
        else:
            interpolated = train_ops.three_interpolate(known_features, idx, weight)
        if skip_features is not None:
            interpolated = torch.cat([interpolated, skip_features], dim=-1)
        return self.mlp(interpolated)

    def _preproject(self) -> bool:
        """Whether to apply the first layer before interpolating: when it is no wider than the
        known features (then the interpolation moves no more data and the GEMM shrinks).
        """
        return self.spec.mlp[0] <= self.known_channels

    def _preprojected(
        self,
        unknown_xyz: torch.Tensor,
        skip_features: torch.Tensor | None,
        known_features: torch.Tensor,
        idx: torch.Tensor | None,
        weight: torch.Tensor | None,
    ) -> torch.Tensor:
        """The first layer's pre-activation, with its known-feature part applied before the
        interpolation: ``W_k interp(f) + W_s s + b = interp(W_k f + b) + W_s s`` because the
        interpolation is linear and its weights sum to 1. The GEMM then runs on the M coarse
        points instead of the N fine ones.
        """
        w, bias = self.mlp.layer_affine(0)
        projected = F.linear(known_features, w[:, : self.known_channels], bias)  # (B, M, l_1)
        if idx is None:
            z = projected.expand(-1, unknown_xyz.shape[1], -1).contiguous()
        else:
            assert weight is not None
            z = train_ops.three_interpolate(projected, idx, weight)
        if skip_features is not None:
            flat = z.view(-1, z.shape[-1])
            skip = skip_features.reshape(-1, skip_features.shape[-1])
            z = torch.addmm(flat, skip, w[:, self.known_channels :].t()).view_as(z)
        return z
