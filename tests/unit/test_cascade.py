"""CascadePlanner: the network's first grasps re-ranked by a grasp classifier."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from graspnet2.baselines.cascade import CascadePlanner, GraspReranker, RerankConfig
from graspnet2.baselines.errors import BaselineError
from graspnet2.eval.grasp_planner import NetworkPlanner, PlannerInput
from graspnet2.inference import GraspPredictor
from tests.unit.test_inference import StandInNet, box_scene, small_config


class _Classifier(nn.Module):
    """Logits from where a grasp's points lie in its own frame: an order of its own."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return 5.0 * points[..., 0].mean(dim=1) + 5.0 * points[..., 1].mean(dim=1)


def _observation(seed: int = 0) -> PlannerInput:
    return PlannerInput(
        points_scene=box_scene(0.03),
        depth_m=None,
        intrinsics=None,
        T_scene_cam=None,
        seed=seed,
        scene_state=None,
    )


def _network() -> NetworkPlanner:
    # the box top first (its grasps hold box points between the fingers, the ground ones none)
    config = small_config(category_threshold=0.3, rank_height_weight_per_m=100.0)
    return NetworkPlanner(GraspPredictor(StandInNet(), config))


def test_the_first_grasps_come_by_classifier_times_the_networks_key() -> None:
    network = _network()
    proposed = network(_observation())
    assert len(proposed) > 12
    cascade = CascadePlanner(network, GraspReranker(_Classifier(), config=RerankConfig(top_k=12)))
    grasps = cascade(_observation())
    assert len(grasps) == 12
    assert np.all(np.diff(grasps.rank_key) <= 1e-12)  # best first by the key it holds
    # the same 12 grasps as the network's first 12, in another order
    first = proposed.first(12)
    assert sorted(map(tuple, grasps.points.round(9))) == sorted(map(tuple, first.points.round(9)))
    assert not np.array_equal(grasps.points, first.points)
    # each key is the classifier's probability times the network's own key, so never above it
    own = {tuple(p.round(9)): k for p, k in zip(first.points, first.rank_key, strict=True)}
    assert all(
        k <= own[tuple(p.round(9))] + 1e-12
        for p, k in zip(grasps.points, grasps.rank_key, strict=True)
    )


def test_a_zero_weight_keeps_the_networks_order_and_bad_settings_are_refused() -> None:
    network = _network()
    same = CascadePlanner(
        network, GraspReranker(_Classifier(), config=RerankConfig(top_k=8, classifier_weight=0.0))
    )(_observation())
    first = network(_observation()).first(8)
    assert np.array_equal(same.points, first.points)
    assert np.allclose(same.rank_key, first.rank_key)
    with pytest.raises(BaselineError, match="top_k"):
        GraspReranker(_Classifier(), config=RerankConfig(top_k=0))
    with pytest.raises(BaselineError, match="classifier_weight"):
        RerankConfig(classifier_weight=-1.0)
    with pytest.raises(BaselineError, match="classifier_checkpoint is missing"):
        GraspReranker.from_config(RerankConfig())


def test_a_classifier_for_another_gripper_or_a_bad_cloud_is_refused() -> None:
    from graspnet2.geometry.gripper import GripperSpec

    network = _network()
    wide = GripperSpec(name="wide", max_opening_m=0.085)
    with pytest.raises(BaselineError, match="trained for the gripper"):
        CascadePlanner(network, GraspReranker(_Classifier(), gripper=wide))
    stage = GraspReranker(
        _Classifier(), gripper=network.predictor.gripper, config=RerankConfig(top_k=4)
    )
    grasps = network(_observation())
    with pytest.raises(BaselineError, match=r"finite \(N, 3\) cloud"):
        stage(grasps, np.zeros((10, 2)))
    with pytest.raises(BaselineError, match=r"finite \(N, 3\) cloud"):
        stage(grasps, np.full((10, 3), np.nan))
    assert len(stage(grasps, _observation().points_scene)) == 4
