"""PredictorConfig.symmetry_passes: the network averaged over turned and mirrored clouds
(nn/symmetries.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from graspnet2.inference import GraspPredictor, InferenceConfigError
from graspnet2.inference.predictor_config import PredictorConfig
from graspnet2.nn.heads import GraspNetOutput, bin_centre_openings
from graspnet2.nn.symmetries import SYMMETRIES, symmetric_output
from tests.unit.test_inference import box_scene, small_config

BINS = 12


class _OpeningRule(nn.Module):
    """Predicts from each point's input coordinates: score and P_category from its height and
    distance to the vertical axis (unchanged by a turn or a mirror), the normal up, and bin
    logits that prefer openings along ``direction(points)`` (B, N, 3) of the input frame."""

    def __init__(self, direction) -> None:
        super().__init__()
        self.direction = direction

    def forward(self, points: torch.Tensor) -> GraspNetOutput:
        B, N, _ = points.shape
        radial = points[..., :2].norm(dim=-1)
        normal = torch.zeros(B, N, 3)
        normal[..., 2] = 1.0
        bins = torch.arange(BINS).expand(B, N, BINS)
        openings = bin_centre_openings(normal[..., None, :].expand(B, N, BINS, 3), bins, BINS)
        along = (openings * self.direction(points)[..., None, :]).sum(-1).abs()
        logits = 6.0 * along - 3.0
        rotation = bin_centre_openings(normal, logits.argmax(-1), BINS)
        return GraspNetOutput(
            score=torch.sigmoid(points[..., 2] - radial),
            category_logits=torch.stack([torch.zeros(B, N), 2.0 * radial - points[..., 2]], -1),
            normal=normal,
            rotation=rotation,
            rotation_projected=rotation,
            rotation_bin_logits=logits,
        )


def _radial(points: torch.Tensor) -> torch.Tensor:
    d = torch.zeros_like(points)
    d[..., :2] = points[..., :2]
    return torch.nn.functional.normalize(d, dim=-1)


def _input_x(points: torch.Tensor) -> torch.Tensor:
    d = torch.zeros_like(points)
    d[..., 0] = 1.0
    return d


def _cloud(seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 64, 3, generator=g) * 2 - 1


def test_an_equivariant_network_is_unchanged_by_the_averaging() -> None:
    # openings along the radial direction turn and mirror with the cloud: every pass, mapped
    # back, says the same, so the mean is the one pass
    net, points = _OpeningRule(_radial), _cloud()
    one = net(points)
    for passes in (2, 4, 8):
        mean = symmetric_output(net, points, passes)
        assert torch.allclose(mean.score, one.score, atol=1e-6)
        assert torch.allclose(mean.category_prob, one.category_prob, atol=1e-5)
        assert torch.allclose(mean.normal, one.normal, atol=1e-6)
        probs, expected = (torch.sigmoid(o.rotation_bin_logits) for o in (mean, one))
        assert torch.allclose(probs, expected, atol=1e-5)
        assert torch.allclose(mean.rotation_projected, one.rotation_projected, atol=1e-5)


class _TiltedRule(nn.Module):
    """An equivariant stand-in with tilted normals: n = normalize(p + 0.3 z) turns and mirrors
    with the cloud (some points have |n_x| >= 0.9, where the tangent frame's helper axis
    switches), and the bins prefer the radial direction projected on each point's plane."""

    def forward(self, points: torch.Tensor) -> GraspNetOutput:
        B, N, _ = points.shape
        normal = torch.nn.functional.normalize(points + torch.tensor([0.0, 0.0, 0.3]), dim=-1)
        bins = torch.arange(BINS).expand(B, N, BINS)
        openings = bin_centre_openings(normal[..., None, :].expand(B, N, BINS, 3), bins, BINS)
        radial = _radial(points)
        radial = torch.nn.functional.normalize(
            radial - (radial * normal).sum(-1, keepdim=True) * normal, dim=-1
        )
        logits = 6.0 * (openings * radial[..., None, :]).sum(-1).abs() - 3.0
        rotation = bin_centre_openings(normal, logits.argmax(-1), BINS)
        return GraspNetOutput(
            score=torch.sigmoid(points[..., 2]),
            category_logits=torch.stack([torch.zeros(B, N), points[..., 2]], -1),
            normal=normal,
            rotation=rotation,
            rotation_projected=rotation,
            rotation_bin_logits=logits,
        )


def test_tilted_normals_come_back_by_the_transform_and_the_bins_into_one_frame() -> None:
    # a transposed mapping (A.T for A) passes with upright normals, not with these
    points = _cloud(1) * torch.tensor([1.0, 1.0, 0.2])
    net = _TiltedRule()
    one = net(points)
    assert (one.normal[..., 0].abs() >= 0.9).any()  # the helper-axis switch is exercised
    for passes in (2, 4, 8):
        mean = symmetric_output(net, points, passes)
        assert torch.allclose(mean.normal, one.normal, atol=1e-5)
        probs, expected = (torch.sigmoid(o.rotation_bin_logits) for o in (mean, one))
        # linear interpolation between the passes' bin grids: a few hundredths
        assert (probs - expected).abs().max() < 0.05


def test_a_preference_of_the_input_frame_is_averaged_over_the_turns() -> None:
    # a network that always prefers its own input's x axis: a half turn or a mirror keeps that
    # line, a quarter turn makes it y, so with the quarter turns x and y become equally likely
    net, points = _OpeningRule(_input_x), _cloud()
    along_x, along_y = 5, 0  # bins 7.5 deg off +x and off -y (frame e1 = -y, e2 = +x)
    two = torch.sigmoid(symmetric_output(net, points, 2).rotation_bin_logits)
    assert torch.all(two[..., along_x] > two[..., along_y] + 0.5)
    for passes in (4, 8):
        mean = torch.sigmoid(symmetric_output(net, points, passes).rotation_bin_logits)
        assert torch.allclose(mean[..., along_x], mean[..., along_y], atol=1e-5)


def test_the_symmetries_are_the_totes_orthogonal_maps_of_the_vertical() -> None:
    assert len(SYMMETRIES) == 8 and torch.equal(SYMMETRIES[0], torch.eye(3))
    for A in SYMMETRIES:
        assert torch.allclose(A @ A.T, torch.eye(3)) and A[2, 2] == 1.0
    assert len({tuple(A.flatten().tolist()) for A in SYMMETRIES}) == 8
    # turns first (the better 4 on the test views), then the mirrored four
    assert [round(float(torch.linalg.det(A))) for A in SYMMETRIES] == [1] * 4 + [-1] * 4
    assert torch.equal(SYMMETRIES[1], torch.diag(torch.tensor([-1.0, -1.0, 1.0])))


def test_the_predictor_with_passes_gives_the_grasps_of_an_equivariant_network() -> None:
    cloud = box_scene(0.03)
    grasps = {
        k: GraspPredictor(
            _OpeningRule(_radial), small_config(category_threshold=0.3, symmetry_passes=k)
        ).predict(cloud)
        for k in (1, 4)
    }
    assert len(grasps[1]) > 10
    assert np.allclose(grasps[4].points, grasps[1].points)
    assert np.allclose(grasps[4].opening, grasps[1].opening, atol=1e-5)
    assert np.allclose(grasps[4].category_prob, grasps[1].category_prob, atol=1e-5)


def test_the_default_averages_the_half_turn_the_paper_one_pass_and_bad_counts_are_refused():
    assert PredictorConfig().symmetry_passes == 2
    assert PredictorConfig.paper().symmetry_passes == 1
    for bad in (0, 9):
        with pytest.raises(InferenceConfigError, match="symmetry_passes"):
            PredictorConfig(symmetry_passes=bad)
