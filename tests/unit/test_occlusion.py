"""geometry/occlusion.py: the gripper's reach behind the surface the camera saw."""

from __future__ import annotations

import numpy as np

from graspnet2.geometry.camera import CameraIntrinsics, look_at
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.geometry.occlusion import (
    behind_surface_m,
    box_samples_grasp,
    observed_depth_image,
)

INTR = CameraIntrinsics(width=640, height=480, fx=600.0, fy=600.0, cx=319.5, cy=239.5)
T_SCENE_CAM = look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3))  # 1 m above, looking down


def _plate(z: float, half_m: float = 0.15, step_m: float = 0.001) -> np.ndarray:
    """A dense horizontal square of points at height ``z``."""
    g = np.arange(-half_m, half_m + 1e-9, step_m)
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)


def _top_down_grasp(tip_z: float) -> np.ndarray:
    """A grasp approaching straight down (+z of the grasp = scene -z), fingertips at tip_z."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = tip_z
    return T[None]


def test_the_depth_image_keeps_the_nearest_point_per_pixel() -> None:
    points = np.concatenate([_plate(0.0), _plate(0.1, half_m=0.03)])
    depth = observed_depth_image(points, T_SCENE_CAM, INTR)
    assert depth.shape == (480, 640)
    assert np.isclose(depth[240, 320], 0.9, atol=1e-9)  # the raised square hides the ground
    assert np.isclose(depth[240, 240], 1.0, atol=1e-9)  # the ground beside it
    assert np.isinf(depth[0, 0])  # no point there: nothing is known


def test_a_deprojected_depth_image_comes_back_pixel_for_pixel() -> None:
    # the pixel convention of camera.deproject / project: a half-pixel shift would move
    # points into their neighbours' pixels and break the equality
    from graspnet2.geometry.camera import deproject

    intr = CameraIntrinsics(width=64, height=48, fx=60.0, fy=55.0, cx=31.5, cy=23.5)
    depth = np.random.default_rng(0).uniform(0.5, 1.5, size=(48, 64))
    depth[5, 7] = np.nan  # no measurement there
    points_cam, _ = deproject(depth, intr)
    T_scene_cam = look_at(np.array([0.3, -0.2, 0.9]), np.zeros(3))
    points_scene = points_cam @ T_scene_cam[:3, :3].T + T_scene_cam[:3, 3]
    again = observed_depth_image(points_scene, T_scene_cam, intr)
    assert np.isinf(again[5, 7])
    depth[5, 7] = np.inf
    np.testing.assert_allclose(again, depth, rtol=0, atol=1e-12)


def test_a_finger_behind_the_seen_top_reaches_into_unseen_space() -> None:
    gripper = GripperSpec()
    # a 10 cm square block's top at z = 0.1, the ground at 0
    points = np.concatenate([_plate(0.0), _plate(0.1, half_m=0.05)])
    depth = observed_depth_image(points, T_SCENE_CAM, INTR)
    # fingertips 2 cm below the top, the open fingers (6 cm apart) over the top: inside the
    # block, behind the surface the camera saw
    inside = behind_surface_m(depth, T_SCENE_CAM, INTR, _top_down_grasp(0.08), gripper)
    assert inside.shape == (1, 3)
    assert inside[0, :2].max() > 0.01
    # the same grasp above the block: every sample in front of the top, seen free
    above = behind_surface_m(depth, T_SCENE_CAM, INTR, _top_down_grasp(0.2), gripper)
    assert np.all(above < 0)
    # beside a 5 cm block the fingers descend where the camera sees the ground: free
    narrow = np.concatenate([_plate(0.0), _plate(0.1, half_m=0.025)])
    depth = observed_depth_image(narrow, T_SCENE_CAM, INTR)
    beside = behind_surface_m(depth, T_SCENE_CAM, INTR, _top_down_grasp(0.08), gripper)
    assert np.all(beside[0, :2] < 0)


def test_the_samples_lie_inside_the_boxes() -> None:
    gripper = GripperSpec()
    samples, owner = box_samples_grasp(gripper)
    for b, box in enumerate(gripper.boxes()):
        lo, hi = box.bounds_grasp()
        mine = samples[owner == b]
        assert len(mine) == 36
        assert np.all((mine > lo) & (mine < hi))


def test_the_study_moves_the_unseen_grasps_last_per_view() -> None:
    from tests.apps import load_script

    study = load_script("occlusion_study")
    # two views of three grasps in the planner's order; view 0's first grasp reaches 4 cm
    # behind the surface and collides, view 1's second 1 cm and is positive
    data = {
        "view": np.array([0, 0, 0, 1, 1, 1]),
        "rank": np.array([0, 1, 2, 0, 1, 2]),
        "outcome": np.array([1, 0, 0, 0, 0, 4]),
        "behind": np.array([0.04, -0.1, -0.1, -0.1, 0.01, -0.1]),
        "box": np.tile(np.array([0.04, -0.1, -0.1, -0.1, 0.01, -0.1])[:, None], (1, 3)),
    }
    assert np.isclose(study.first_k(data["view"], data["rank"], data["outcome"] == 0, 1), 0.5)
    out = study.report(data, k=1)
    assert np.isclose(out["planner_order"], 0.5)
    assert np.isclose(out["any_box_demoted_0.0"], 1.0)  # both views' first is now positive
    assert np.isclose(out["any_box_demoted_0.02"], 1.0)  # the 1 cm reach counts as seen
    assert out["any_box_share_unseen_0.0"]["collision"] == 1.0
    assert out["any_box_positive_rate_unseen_seen_0.0"] == [0.5, 0.75]
    assert out["any_box_collision_rate_unseen_seen_0.0"] == [0.5, 0.0]
