"""The opening-vector refinement of inference/rotation.py on analytic clouds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference import InferenceConfigError, RotationRefineConfig, refine_openings
from graspnet2.inference.rotation import RefineCloud

GRIPPER = GripperSpec()  # 60 mm opening, fingers 8 x 20 x 45 mm
UP = np.array([[0.0, 0.0, 1.0]])


def grid(x, y, z, step=0.002):
    xs = np.arange(x[0], x[1] + 1e-9, step)
    ys = np.arange(y[0], y[1] + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)


def box_cloud(half_x: float, half_y: float, height: float, walls: bool) -> np.ndarray:
    """A box on the ground: its top, optionally its four walls, and the ground around it."""
    parts = [grid((-half_x, half_x), (-half_y, half_y), height)]
    if walls:
        zs = np.arange(0.002, height, 0.002)
        for sign in (-1.0, 1.0):
            ys = np.arange(-half_y, half_y + 1e-9, 0.002)
            gy, gz = np.meshgrid(ys, zs, indexing="ij")
            parts.append(np.stack([np.full(gy.size, sign * half_x), gy.ravel(), gz.ravel()], 1))
            xs = np.arange(-half_x, half_x + 1e-9, 0.002)
            gx, gz = np.meshgrid(xs, zs, indexing="ij")
            parts.append(np.stack([gx.ravel(), np.full(gx.size, sign * half_y), gz.ravel()], 1))
    g = grid((-0.1, 0.1), (-0.1, 0.1), 0.0, step=0.003)
    parts.append(g[(np.abs(g[:, 0]) > half_x) | (np.abs(g[:, 1]) > half_y)])
    return np.concatenate(parts)


def opening_at(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), math.sin(a), 0.0]])


def refine(cloud, p, r, **config):
    cfg = RotationRefineConfig(max_points=None, **config)
    return refine_openings(
        RefineCloud(cloud, cfg), np.atleast_2d(p), UP, r, GRIPPER, cfg, clearance_m=0.003
    )


def axis_angle_deg(r: np.ndarray, axis: np.ndarray) -> float:
    """Angle between r and an axis modulo r ~ -r."""
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(r, axis))))))


def test_a_long_box_is_closed_across_its_width() -> None:
    # 30 mm wide (x), 100 mm long (y): closing along y lands the fingers on the top; the walls
    # face the pads best when closing along x
    cloud = box_cloud(0.015, 0.05, 0.04, walls=True)
    out = refine(cloud, (0.0, 0.0, 0.04), opening_at(70.0), window_deg=90.0)
    assert out.qualified[0]
    assert axis_angle_deg(out.opening[0], np.array([1.0, 0, 0])) <= 10.0 + 1e-6
    np.testing.assert_allclose(out.opening[0] @ UP[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out.opening[0]), 1.0)


def test_without_walls_the_smallest_rotation_that_clears_the_box_wins() -> None:
    # only the top is seen: every rotation whose fingers pass the box scores alike, and the
    # prior keeps the one nearest the network's (70 - 30 = 40 deg clears the 30 mm width)
    cloud = box_cloud(0.015, 0.05, 0.04, walls=False)
    out = refine(cloud, (0.0, 0.0, 0.04), opening_at(70.0), window_deg=90.0)
    assert axis_angle_deg(out.opening[0], np.array([1.0, 0, 0])) == pytest.approx(40.0)


def test_a_good_opening_is_kept() -> None:
    cloud = box_cloud(0.015, 0.05, 0.04, walls=False)
    out = refine(cloud, (0.0, 0.0, 0.04), opening_at(0.0), window_deg=90.0)
    np.testing.assert_allclose(out.opening[0], opening_at(0.0)[0], atol=1e-12)
    assert out.angle_rad[0] == 0.0


def test_the_window_limits_the_search() -> None:
    # r at 70 deg from the good axis: +-45 deg cannot reach it (the best within: 25 deg)
    cloud = box_cloud(0.015, 0.05, 0.04, walls=False)
    out = refine(cloud, (0.0, 0.0, 0.04), opening_at(70.0), window_deg=45.0)
    assert abs(out.angle_rad[0]) <= math.radians(45.0) + 1e-9
    assert axis_angle_deg(out.opening[0], np.array([1.0, 0, 0])) >= 25.0 - 1e-6


def test_pads_on_faces_beat_pads_on_edges() -> None:
    # a 30 x 30 mm box with its walls seen: both diagonals fit the opening, so only the contact
    # normals tell face-to-face (0 or 90 deg) from edge-to-edge (45 deg)
    cloud = box_cloud(0.015, 0.015, 0.04, walls=True)
    out = refine(cloud, (0.0, 0.0, 0.04), opening_at(40.0), window_deg=45.0)
    to_face = min(
        axis_angle_deg(out.opening[0], np.array([1.0, 0, 0])),
        axis_angle_deg(out.opening[0], np.array([0, 1.0, 0])),
    )
    assert to_face <= 10.0 + 1e-6  # (edge to edge: 45)


def test_no_qualifying_rotation_keeps_the_network_opening() -> None:
    # a 100 x 100 mm box: the fingers land on its top at every rotation
    cloud = box_cloud(0.05, 0.05, 0.04, walls=False)
    r = opening_at(33.0)
    out = refine(cloud, (0.0, 0.0, 0.04), r, window_deg=90.0)
    assert not out.qualified[0]
    np.testing.assert_allclose(out.opening[0], r[0])


def test_many_candidates_match_one_at_a_time() -> None:
    cloud = box_cloud(0.015, 0.05, 0.04, walls=True)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-0.01, 0.01, 12), rng.uniform(-0.04, 0.04, 12)])
    p = np.column_stack([p, np.full(12, 0.04)])
    r = np.stack([opening_at(a)[0] for a in rng.uniform(0, 180, 12)])
    cfg = RotationRefineConfig(max_points=None, window_deg=90.0)
    rc = RefineCloud(cloud, cfg)
    n = np.repeat(UP, 12, axis=0)
    batch = refine_openings(rc, p, n, r, GRIPPER, cfg)
    for i in range(12):
        one = refine_openings(rc, p[i : i + 1], n[i : i + 1], r[i : i + 1], GRIPPER, cfg)
        np.testing.assert_allclose(one.opening[0], batch.opening[i], atol=1e-12)


def test_empty_inputs_and_angles() -> None:
    cfg = RotationRefineConfig()
    rc = RefineCloud(np.zeros((0, 3)), cfg)
    out = refine_openings(rc, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), GRIPPER, cfg)
    assert out.opening.shape == (0, 3)
    deg = np.degrees(RotationRefineConfig(window_deg=90.0, step_deg=15.0).angles_rad())
    assert deg[0] == 0 and len(deg) == 12 and -90.0 in np.round(deg) and 90.0 not in deg
    assert len(RotationRefineConfig(window_deg=45.0, step_deg=15.0).angles_rad()) == 7


@pytest.mark.parametrize(
    "field, value",
    [("window_deg", 100.0), ("step_deg", 0.0), ("max_points", 3), ("contact_band_m", -1.0)],
)
def test_bad_config_is_refused(field, value) -> None:
    with pytest.raises(InferenceConfigError, match=field):
        RotationRefineConfig(**{field: value})


def test_the_predictor_refines_r_only() -> None:
    # a 30 x 100 mm box with walls; the stand-in network's r points along the box (0.3 rad off
    # y): the refinement turns the top-centre grasps to close across the box
    from graspnet2.inference import GraspPredictor
    from tests.unit.test_inference import StandInNet, small_config

    rng = np.random.default_rng(0)
    cloud = box_cloud(0.015, 0.05, 0.04, walls=True)
    cloud = cloud[rng.choice(len(cloud), 4000, replace=False)]
    net_r = (0.3, 1.0, 0.0)
    # the ground filter off: a turned r turns the fingers, so it would keep other ground-level
    # grasps, and this test compares the same grasps with and without the refinement
    common = {"category_threshold": 0.1, "ground_tolerance_m": 1.0}
    off = GraspPredictor(StandInNet(net_r), small_config(refine_rotation=False, **common))
    on = GraspPredictor(StandInNet(net_r), small_config(refine_rotation=True, **common))
    (a, ta), (b, tb) = off.predict_timed(cloud), on.predict_timed(cloud)
    assert ta.rotation_ms == 0.0 < tb.rotation_ms
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.approach, b.approach)
    np.testing.assert_allclose(np.einsum("ij,ij->i", b.opening, b.approach), 0.0, atol=1e-12)
    top = np.flatnonzero((np.abs(b.points[:, 2] - 0.04) < 1e-9) & (np.abs(b.points[:, 1]) < 0.02))
    assert len(top) > 0
    across = np.abs(b.opening[top, 0])  # |cos| to the box's short axis x
    assert np.median(across) > np.cos(np.radians(15.0)) > np.median(np.abs(a.opening[top, 0]))
