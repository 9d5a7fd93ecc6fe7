"""scripts/symmetry_study.py: what each number of symmetry passes gives at labelled points."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from graspnet2.data.schema import LABEL_CATEGORY, LABEL_NORMAL, MASK_CATEGORY, MASK_ROTATION
from graspnet2.nn.heads import tangent_frames_torch
from tests.apps import load_script
from tests.unit.test_symmetries import BINS, _cloud, _input_x, _OpeningRule, _radial


@pytest.fixture(scope="module")
def study():
    return load_script("symmetry_study")


def _batch(points: torch.Tensor, valid_direction) -> SimpleNamespace:
    """Every point labelled positive with an up normal, its valid bins the one holding
    ``valid_direction(points)`` and the one before it (a direction on a bin edge, as x is,
    has the two as equally good)."""
    B, N, _ = points.shape
    labels = torch.zeros(B, N, 8)
    labels[..., LABEL_NORMAL] = torch.tensor([0.0, 0.0, 1.0])
    labels[..., LABEL_CATEGORY] = 1.0
    masks = torch.ones(B, N, 4)
    e1, e2 = tangent_frames_torch(labels[..., LABEL_NORMAL])
    d = valid_direction(points)
    angle = torch.remainder(torch.atan2((d * e2).sum(-1), (d * e1).sum(-1)), torch.pi)
    bins = (angle * BINS / torch.pi).long().clamp(0, BINS - 1)
    assert masks[..., MASK_CATEGORY].all() and masks[..., MASK_ROTATION].all()
    return SimpleNamespace(
        points=points,
        labels=labels,
        masks=masks,
        rotation_bins=(1 << bins) | (1 << torch.remainder(bins - 1, BINS)),
        num_rotation_bins=BINS,
        neighbourhoods=None,
    )


def test_an_equivariant_network_scores_the_same_with_every_number_of_passes(study) -> None:
    points = _cloud()
    module = SimpleNamespace(net=_OpeningRule(_radial))
    report = study.study(module, [_batch(points, _radial)], batches=1)
    for k in ("1", "2", "4", "8"):
        assert report[k]["rotation_valid"] == pytest.approx(1.0)
        assert report[k]["rotation_points"] == points.shape[1]


def test_a_frame_bound_guess_is_kept_by_a_half_turn(study) -> None:
    # the network always opens along its input's x, and x is the valid line: one pass and a
    # half turn (which keeps the line) are right everywhere
    points = _cloud()
    net = _OpeningRule(_input_x)
    report = study.study(SimpleNamespace(net=net), [_batch(points, _input_x)], batches=1)
    assert report["1"]["rotation_valid"] == pytest.approx(1.0)
    assert report["2"]["rotation_valid"] == pytest.approx(1.0)


def test_above_threshold_counts_the_points_the_planner_would_grasp(study, monkeypatch) -> None:
    points = _cloud()
    net = _OpeningRule(_radial)
    monkeypatch.setattr(study, "THRESHOLD", 0.6)  # the stand-in's P_category is 0.27-0.95
    report = study.study(SimpleNamespace(net=net), [_batch(points, _radial)], batches=1)
    above = report["1"]["above_threshold"]
    expected = int((net(points).category_prob > study.THRESHOLD).sum())
    assert above["threshold"] == study.THRESHOLD
    assert above["rotation_points"] == expected and 0 < expected < points.shape[1]
    assert above["rotation_valid"] == pytest.approx(1.0)
