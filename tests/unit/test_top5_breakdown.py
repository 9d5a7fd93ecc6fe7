"""scripts/top5_breakdown.py: the rotation misses' distance to a valid bin, and the shares."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.apps import load_script


@pytest.fixture(scope="module")
def breakdown():
    return load_script("top5_breakdown")


def test_distance_to_the_nearest_valid_bin_is_circular_over_the_half_turn(breakdown) -> None:
    deg = torch.deg2rad(torch.tensor([7.0, 22.5, 175.0, 100.0]))
    only_bin0 = torch.tensor([1, 1, 1, 0], dtype=torch.int64)  # the last point: no valid bin
    d = breakdown.distance_to_valid_bins_deg(deg, only_bin0, 12)
    assert d[0] == pytest.approx(0.0)  # inside bin 0 (0-15 deg)
    assert d[1] == pytest.approx(7.5, abs=1e-4)  # one bin off: its centre is 7.5 deg from the edge
    assert d[2] == pytest.approx(5.0, abs=1e-4)  # 175 deg is 5 deg before 180 = bin 0's start
    assert math.isinf(float(d[3]))
    two = torch.tensor([(1 << 3) | (1 << 9)], dtype=torch.int64)  # bins 45-60 and 135-150 deg
    assert breakdown.distance_to_valid_bins_deg(torch.deg2rad(torch.tensor([70.0])), two, 12)[
        0
    ] == pytest.approx(10.0, abs=1e-4)


def test_opening_angles_are_measured_in_the_label_normals_tangent_frame(breakdown) -> None:
    from graspnet2.nn.heads import tangent_frames_torch

    normal = torch.nn.functional.normalize(torch.tensor([[0.2, -0.3, -0.9]]), dim=-1)
    e1, e2 = tangent_frames_torch(normal)
    theta = math.radians(40.0)
    r = math.cos(theta) * e1 + math.sin(theta) * e2
    assert float(breakdown.opening_angles(r, normal)[0]) == pytest.approx(theta, abs=1e-5)
    assert float(breakdown.opening_angles(-r, normal)[0]) == pytest.approx(theta, abs=1e-5)


def test_summary_shares_count_every_point_once(breakdown) -> None:
    part = {
        "top": 10, "positive": 9, "approach": 8, "right": 5,
        "valid": np.array([True, False, False, True]),
        "head_bin_valid": np.array([True, True, False, True]),
        "miss_deg": np.array([0.0, 7.5, 40.0, 0.0]),
        "to_label_deg": np.array([3.0, 20.0, 50.0, 10.0]),
        "valid_bins": np.array([1, 1, 2, 1]),
    }  # fmt: skip
    s = breakdown.summarise([part, part])
    assert s["top5_points"] == 20 and s["top5_precision"] == 0.5 and s["top5_positive"] == 0.9
    assert s["rotation_valid"] == 0.5
    assert s["rotation_valid_in_label_frame"] == 0.75
    assert s["misses_by_distance_to_a_valid_bin_deg"]["5-10"] == 0.5
    assert s["misses_by_distance_to_a_valid_bin_deg"]["30-90.01"] == 0.5
    assert s["valid_by_number_of_valid_bins"][1] == {"points": 6, "valid": 2 / 3}
    assert s["to_label_r_within_deg"][15.0] == 0.5


def test_the_points_are_ranked_as_the_planner_ranks_grasps(breakdown) -> None:
    from types import SimpleNamespace

    logit = torch.tensor([[2.0, 0.0, -2.0]])
    bins = torch.full((1, 3, 12), -9.0)
    bins[0, :, 4] = torch.tensor([-3.0, 0.0, 3.0])
    out = SimpleNamespace(
        category_logits=torch.stack([torch.zeros_like(logit), logit], dim=-1),
        score=torch.tensor([[0.1, 0.9, 0.5]]),
        rotation_bin_logits=bins,
    )
    prob = torch.sigmoid(logit)  # the softmax of (0, logit)
    assert torch.allclose(breakdown.ranking(out, "category_prob"), prob)
    assert torch.equal(breakdown.ranking(out, "score"), out.score)
    expected = prob * torch.sigmoid(torch.tensor([[-3.0, 0.0, 3.0]]))
    assert torch.allclose(breakdown.ranking(out, "confidence"), expected)
