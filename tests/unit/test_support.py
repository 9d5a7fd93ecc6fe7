"""inference/support.py: grasps with a fingertip over space the camera never saw go last."""

from __future__ import annotations

import numpy as np

from graspnet2.geometry.approach import grasp_frames
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference import GraspPredictor
from graspnet2.inference.support import unseen_below
from tests.unit.test_inference import StandInNet, box_scene, grid, small_config

GRIPPER = GripperSpec()


def shadowed_scene() -> np.ndarray:
    """A 30 mm box on a ground that the camera did not see beyond the box's +x side for y > 0
    (a shadow)."""
    cloud = box_scene(0.03)
    shadow = (cloud[:, 2] < 1e-9) & (cloud[:, 0] > 0.015) & (cloud[:, 1] > 0.0)
    return cloud[~shadow]


def top_down(y: float, depth: float = 0.02) -> np.ndarray:
    """A top-down grasp on the box top at (0, y), opening along x (tips at x = +-0.034)."""
    p = np.array([[0.0, y, 0.03]])
    return grasp_frames(p, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]), depth)


def test_a_fingertip_over_the_shadow_is_unseen_one_over_the_ground_is_not() -> None:
    cloud = shadowed_scene()
    # the +x tip over the shadow at y = 0.018, over the seen ground at y = -0.018
    T = np.concatenate([top_down(0.018), top_down(-0.018)])
    flags = unseen_below(cloud, T, GRIPPER, None, radius_m=0.01)
    assert flags.tolist() == [True, False]
    # a tip above the ground patch but lower than every point near it sees nothing below
    sunk = top_down(-0.018, depth=0.05)  # tips at z = -0.02
    assert unseen_below(cloud, sunk, GRIPPER, None, radius_m=0.01).tolist() == [True]
    # no cloud at all: nothing is seen
    assert unseen_below(np.zeros((0, 3)), T, GRIPPER, None, 0.01).tolist() == [True, True]


def test_the_predictor_tries_the_seen_grasps_first() -> None:
    cloud = np.concatenate([shadowed_scene(), grid((-0.015, 0.015), (-0.02, 0.02), 0.03)])
    config = small_config(category_threshold=0.3)
    net = StandInNet(opening=(1.0, 0.0, 0.0))
    plain = GraspPredictor(net, config).predict(cloud)
    demoted = GraspPredictor(net, small_config(category_threshold=0.3, demote_unseen_below=True))
    ranked = demoted.predict(cloud)
    flags = unseen_below(cloud, ranked.poses, GRIPPER, None, radius_m=0.01)
    assert flags.any() and (~flags).any()
    first_unseen = int(np.argmax(flags))
    assert flags[first_unseen:].all() and not flags[:first_unseen].any()  # seen, then unseen
    assert len(ranked) == len(plain)  # the same grasps, reordered
    assert unseen_below(cloud, plain.poses[:1], GRIPPER, None, 0.01)[0]  # score's best is unseen
