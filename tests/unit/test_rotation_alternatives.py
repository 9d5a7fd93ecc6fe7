"""PredictorConfig.rotation_alternatives: a point whose most probable rotation bin fails the
depth or collision filter tries its next most probable bins (inference/alternatives.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from graspnet2.inference import GraspPredictor, InferenceConfigError
from graspnet2.inference.alternatives import bin_alternatives, with_alternatives
from graspnet2.inference.postprocess import PointPredictions, first_per_point, rank_candidates
from graspnet2.inference.predictor_config import PredictorConfig
from graspnet2.nn.heads import bin_centre_openings
from tests.unit.test_inference import StandInNet, box_scene, small_config

BINS = 12
#: about n = up the tangent frame is e1 = -y, e2 = +x: bin 5's centre (82.5 deg) lies 7.5 deg
#: off the x axis, bin 0's (7.5 deg) 7.5 deg off -y
ALONG_X, ACROSS_Y = 5, 0


class _TwoBinStandIn(StandInNet):
    """The stand-in with bin logits: bin 5 (the opening along x) most probable, bin 0 (along
    y) next, every other bin far below."""

    def forward(self, points):
        out = super().forward(points)
        logits = torch.full((*points.shape[:2], BINS), -8.0)
        logits[..., ALONG_X] = 3.0
        logits[..., ACROSS_Y] = 1.0
        rotation = bin_centre_openings(out.normal, torch.full(points.shape[:2], ALONG_X), BINS)
        return dataclasses.replace(
            out, rotation=rotation, rotation_projected=rotation, rotation_bin_logits=logits
        )


def _box_top_grasps(alternatives: int):
    # a box 90 mm long in x and 30 mm in y, 30 mm tall: fingers opening along x (60 mm apart)
    # land on its top, opening along y they pass beside it
    cloud = box_scene(0.03, half_x=0.045, half_y=0.015)
    config = small_config(
        category_threshold=0.0,
        rank_by="confidence",
        min_depth_m=0.01,
        collision_check=True,
        rotation_alternatives=alternatives,
    )
    grasps = GraspPredictor(_TwoBinStandIn(), config).predict(cloud)
    on_top = np.abs(grasps.points[:, 2] - 0.03) < 1e-9
    return grasps, on_top


def test_a_point_whose_first_bin_collides_takes_its_next_bin() -> None:
    alone, top_alone = _box_top_grasps(1)
    assert not top_alone.any()  # the head's bin lands the fingers on the box: no grasp there
    grasps, on_top = _box_top_grasps(2)
    assert on_top.sum() > 10
    # the opening is bin 0's centre, 7.5 deg off the y axis, and ranked by that bin's sigmoid
    r = grasps.opening[on_top]
    assert np.allclose(np.abs(r[:, 1]), math.cos(math.radians(7.5)), atol=1e-6)
    confidence = 1.0 / (1.0 + math.exp(-1.0))
    assert np.allclose(grasps.rank_key[on_top], grasps.category_prob[on_top] * confidence)
    # the ground points' grasps (their first bin passes) are the same in both
    assert len(grasps) == len(alone) + on_top.sum()
    assert np.all(np.diff(grasps.rank_key) <= 1e-12)


def test_more_alternatives_keep_one_grasp_per_point_and_every_earlier_grasp() -> None:
    grasps, _ = _box_top_grasps(4)
    _, counts = np.unique(grasps.points.round(9), axis=0, return_counts=True)
    assert counts.max() == 1
    two, _ = _box_top_grasps(2)
    # a point whose first or second bin passed keeps that grasp; more bins only add points
    first = dict(
        zip(map(tuple, grasps.points.round(9)), map(tuple, grasps.opening.round(9)), strict=True)
    )
    assert all(
        first[p] == r
        for p, r in zip(
            map(tuple, two.points.round(9)), map(tuple, two.opening.round(9)), strict=True
        )
    )


def test_bin_alternatives_are_the_most_probable_bins_head_bin_first() -> None:
    net = _TwoBinStandIn()
    out = net(torch.zeros(1, 4, 3))
    rotation, confidence = bin_alternatives(out, 3)
    assert rotation.shape == (1, 4, 3, 3) and confidence.shape == (1, 4, 3)
    assert torch.allclose(rotation[..., 0, :], out.rotation_projected)
    assert torch.allclose(confidence[0, 0], torch.sigmoid(torch.tensor([3.0, 1.0, -8.0])))
    assert bin_alternatives(StandInNet()(torch.zeros(1, 4, 3)), 3) is None  # a regressed r


def _predictions(rows: int) -> PointPredictions:
    return PointPredictions(
        index=np.arange(rows) + 10,
        score=np.full(rows, 0.5),
        category_prob=np.linspace(0.9, 0.6, rows),
        normal=np.tile([0.0, 0.0, 1.0], (rows, 1)),
        rotation=np.tile([1.0, 0.0, 0.0], (rows, 1)),
        rotation_confidence=np.full(rows, 0.8),
    )


def test_candidates_are_grouped_by_point_with_its_bins_in_order() -> None:
    base = _predictions(3)
    rotation = np.stack([base.rotation, np.tile([0.0, 1.0, 0.0], (3, 1))], axis=1)
    expanded = with_alternatives(base, rotation, np.array([[0.8, 0.3]] * 3))
    assert len(expanded) == 6 and expanded.alternative.tolist() == [0, 0, 0, 1, 1, 1]
    config = PredictorConfig(rank_by="confidence", max_candidates=2)
    ranked = rank_candidates(expanded, np.arange(6), config, np.zeros((20, 3)))
    # the two best points, each followed by its alternative; the third point left out
    assert ranked.index.tolist() == [10, 10, 11, 11]
    assert ranked.alternative.tolist() == [0, 1, 0, 1]
    assert np.allclose(ranked.rotation[1], [0.0, 1.0, 0.0])


def test_first_per_point_keeps_each_points_first_surviving_row_by_key() -> None:
    owner = np.array([7, 7, 8, 8, 9])
    key = np.array([0.9, 0.4, 0.8, 0.7, 0.5])
    assert first_per_point(np.array([1, 2, 3, 4]), owner, key).tolist() == [2, 4, 1]


def test_the_default_is_the_heads_bin_alone_and_a_bad_count_is_refused() -> None:
    assert PredictorConfig().rotation_alternatives == 1
    for bad in (0, 13):
        with pytest.raises(InferenceConfigError, match="rotation_alternatives"):
            PredictorConfig(rotation_alternatives=bad)


def test_a_bin_reaching_below_the_ground_makes_way_for_the_next() -> None:
    from graspnet2.geometry.approach import CloudIndex
    from graspnet2.geometry.gripper import GripperSpec
    from graspnet2.inference.postprocess import _staged_geometry

    # a side grasp 2 cm above the ground: opening vertically puts a finger 18 mm below it,
    # opening horizontally does not; nothing else is near (the cloud lies 1 m away)
    cloud = CloudIndex(np.array([[1.0, 1.0, 0.0], [1.1, 1.0, 0.0], [1.0, 1.1, 0.0]]))
    p = np.array([[0.0, 0.0, 0.02]] * 2)
    n = np.array([[1.0, 0.0, 0.0]] * 2)
    r = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    owner = np.array([5, 5])
    config = PredictorConfig()
    staged = _staged_geometry(cloud, p, n, r, owner, np.array([0, 1]), GripperSpec(), config)
    assert staged.passed.tolist() == [False, True]
    # with the head's bin alone the stage does not look at the ground (it runs after NMS)
    alone = _staged_geometry(cloud, p[:1], n[:1], r[:1], owner[:1], None, GripperSpec(), config)
    assert alone.passed.tolist() == [True]
