"""inference/crop_edges.py: surfaces cut by a cloud's crop continue past its edges, so eq. 4
stops a finger sent beyond the crop on the object the crop cut (analytic clouds)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from graspnet2.geometry.approach import ApproachConfig, CloudIndex, approach_distance
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference import GraspPredictor, InferenceConfigError
from graspnet2.inference.crop_edges import CropEdgeConfig, extend_crop_edges
from graspnet2.inference.workspace import find_workspace
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.predict import predictor_overrides
from tests.unit.test_inference import StandInNet, grid, small_config

ON = CropEdgeConfig(enabled=True)


def cut_scene() -> np.ndarray:
    """A tote-like crop |x|, |y| <= 0.1 m: the ground, a box top 3 cm high cut by x = 0.1 and a
    2 cm wide one inside the crop."""
    ground = grid((-0.1, 0.1), (-0.1, 0.1), 0.0, 0.004)
    cut = (ground[:, 0] >= 0.06) & (np.abs(ground[:, 1]) <= 0.02)
    inner = (np.abs(ground[:, 0] + 0.04) <= 0.01) & (np.abs(ground[:, 1]) <= 0.02)
    top = grid((0.06, 0.1), (-0.02, 0.02), 0.03, 0.002)
    inner_top = grid((-0.05, -0.03), (-0.02, 0.02), 0.03, 0.002)
    return np.concatenate([ground[~cut & ~inner], top, inner_top])


def _bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return points[:, :2].min(axis=0), points[:, :2].max(axis=0)


def test_points_on_a_crop_edge_are_copied_outward_to_the_reach() -> None:
    pts = cut_scene()
    out = extend_crop_edges(pts, *_bounds(pts), ON)
    np.testing.assert_array_equal(out[: len(pts)], pts)  # the cloud first, unchanged
    beyond = out[out[:, 0] > 0.1 + 1e-9]
    # the box top and the ground both go on past x = 0.1, up to the reach
    assert np.isclose(beyond[:, 2], 0.03).any() and np.isclose(beyond[:, 2], 0.0).any()
    assert beyond[:, 0].max() == pytest.approx(0.1 + ON.reach_m, abs=ON.step_m)
    assert np.all(np.abs(beyond[:, 1]) <= 0.1 + 1e-9)  # shifted along x only
    # every edge of the crop is continued: the ground at the other three as well
    assert (out[:, 0] < -0.1 - 1e-9).any() and (np.abs(out[:, 1]) > 0.1 + 1e-9).any()


def test_a_ragged_border_is_no_crop() -> None:
    pts = cut_scene()
    stray = np.array([[0.16, 0.0, 0.0]])  # one point far out: the +x bound, with 1 point on it
    cloud = np.concatenate([pts, stray])
    out = extend_crop_edges(cloud, *_bounds(cloud), ON)
    assert not (out[:, 0] > 0.16 + 1e-9).any()
    # a subset's own bounds do not matter: the whole cloud's are given
    sub = pts[::3]
    few = dataclasses.replace(ON, min_edge_points=10)  # a third of the 51 points per edge
    assert len(extend_crop_edges(sub, *_bounds(pts), few)) > len(sub)


def test_eq4_stops_a_finger_beyond_the_crop_on_the_cut_object() -> None:
    pts = cut_scene()
    gripper, cfg = GripperSpec(), ApproachConfig()
    p = np.array([[0.085, 0.0, 0.03]])  # on the box top; the +x finger lands past x = 0.1
    n, r = np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]])
    plain = approach_distance(CloudIndex(pts), p, n, r, gripper, cfg)
    extended = CloudIndex(extend_crop_edges(pts, *_bounds(pts), ON))
    cut = approach_distance(extended, p, n, r, gripper, cfg)
    assert plain[0] == pytest.approx(0.03)  # down to the ground beside the box: looks free
    assert cut[0] <= 0.002  # the finger meets the box top continued past the edge


def test_the_predictor_sends_no_finger_past_the_crop_with_it() -> None:
    pts = cut_scene()
    config = small_config(min_depth_m=0.01, collision_check=True, category_threshold=0.3)

    def finger_x(grasps) -> np.ndarray:
        T = grasps.poses
        return np.concatenate([T[:, 0, 3] + s * 0.034 * T[:, 0, 0] for s in (1, -1)])

    plain = GraspPredictor(StandInNet(opening=(1.0, 0.0, 0.0)), config).predict(pts)
    on = dataclasses.replace(config, crop_edges=ON)
    cut = GraspPredictor(StandInNet(opening=(1.0, 0.0, 0.0)), on).predict(pts)
    assert len(plain) and (finger_x(plain) > 0.1).any()
    assert len(cut) and (finger_x(cut) <= 0.1).all()  # grasps left, none past the edge


def test_when_the_edges_block_every_grasp_the_cloud_as_given_is_planned_again() -> None:
    """Only an object cut by the crop: the continued edge blocks every grasp on it (the 40 mm
    box is narrower than the opening, so one finger always lands past x = 0.1). The fall-back
    plans on the cloud as given rather than answer nothing; switched off, nothing comes."""
    ground = grid((-0.1, 0.1), (-0.1, 0.1), 0.0, 0.004)
    under = (ground[:, 0] >= 0.06) & (np.abs(ground[:, 1]) <= 0.02)
    pts = np.concatenate([ground[~under], grid((0.06, 0.1), (-0.02, 0.02), 0.03, 0.002)])
    config = small_config(min_depth_m=0.01, collision_check=True, category_threshold=0.3)
    net = StandInNet(opening=(1.0, 0.0, 0.0))
    blocked = dataclasses.replace(
        config, crop_edges=dataclasses.replace(ON, fallback_uncropped=False)
    )
    nothing = GraspPredictor(net, blocked).predict(pts)
    assert not len(nothing)
    again = GraspPredictor(net, dataclasses.replace(config, crop_edges=ON)).predict(pts)
    assert len(again) and "fallback_uncropped" in again.note
    plain = GraspPredictor(net, config).predict(pts)
    np.testing.assert_allclose(again.poses, plain.poses)  # what the plain cloud gives


def test_windows_of_a_wide_cloud_make_no_edges_of_their_own() -> None:
    """Workspace windows crop the geometry cloud internally: only the whole cloud's bounds are
    crop edges, so every copy lies outside them."""
    # two objects in one corner: the windows' union ends well inside the cloud's bounds
    tops = [grid((x - 0.02, x + 0.02), (-0.22, -0.18), 0.03, 0.002) for x in (-0.2, 0.0)]
    wide = np.concatenate([grid((-0.3, 0.3), (-0.3, 0.3), 0.0, 0.004), *tops])
    config = dataclasses.replace(small_config(), crop_edges=ON)
    predictor = GraspPredictor(StandInNet(), config)
    workspace = find_workspace(wide, 0.1, config.workspace)
    assert len(workspace.windows) > 1 and not workspace.whole_cloud
    geometry = predictor._geometry_cloud(wide, workspace)
    inside = np.all(np.abs(geometry[:, :2]) <= 0.3 + 1e-9, axis=1)
    plain = GraspPredictor(StandInNet(), small_config())._geometry_cloud(wide, workspace)
    assert inside.sum() == len(plain)  # the copies are all past the cloud's own bounds
    assert len(geometry) == len(plain) or (~inside).any()


def test_the_predictor_node_builds_and_checks_the_crop_edge_settings() -> None:
    values = predictor_overrides({"crop_edges": {"enabled": True, "reach_m": 0.04}})
    assert values["crop_edges"] == CropEdgeConfig(enabled=True, reach_m=0.04)
    with pytest.raises(ConfigError, match=r"predictor\.crop_edges.*did you mean enabled"):
        predictor_overrides({"crop_edges": {"enabld": True}})


def test_crop_edge_settings_are_checked() -> None:
    with pytest.raises(InferenceConfigError, match="reach_m"):
        CropEdgeConfig(reach_m=0.0)
