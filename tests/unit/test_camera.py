"""Tests for graspnet2.geometry.camera: intrinsics, look-at poses, random poses, (de)projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspnet2.exceptions import Graspnet2Error
from graspnet2.geometry.camera import (
    CameraError,
    CameraIntrinsics,
    camera_pose_on_sphere,
    deproject,
    look_at,
    pixel_rays_cam,
    project,
    sample_camera_pose,
    transform_points,
)
from tests.import_probe import packages_loaded_by, probe_group


def assert_rigid(T: np.ndarray, atol: float = 1e-9) -> None:
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=atol)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=atol)


def point_in_camera(T_world_cam: np.ndarray, p_world) -> np.ndarray:
    return transform_points(np.linalg.inv(T_world_cam), np.asarray(p_world)[None])[0]


# ---------------------------------------------------------------------------------------------
# intrinsics


def test_default_intrinsics_are_realsense_like():
    K = CameraIntrinsics()
    assert K.shape == (480, 640)
    assert K.fov_y_deg == pytest.approx(42.6, abs=0.2)
    np.testing.assert_allclose(K.K, [[615, 0, 319.5], [0, 615, 239.5], [0, 0, 1]])


def test_from_fov_round_trip_and_centred_principal_point():
    K = CameraIntrinsics.from_fov(640, 480, 42.5)
    assert K.fov_y_deg == pytest.approx(42.5)
    assert K.fx == K.fy
    assert (K.cx, K.cy) == (319.5, 239.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": -4},
        {"width": 640.5},
        {"fx": 0.0},
        {"fy": -1.0},
        {"fx": float("nan")},
        {"cx": float("inf")},
    ],
)
def test_invalid_intrinsics_raise(kwargs):
    with pytest.raises(CameraError) as info:
        CameraIntrinsics(**kwargs)
    assert isinstance(info.value, ValueError) and isinstance(info.value, Graspnet2Error)
    assert next(iter(kwargs)) in str(info.value) or "focal" in str(info.value)


@pytest.mark.parametrize("fov", [0.0, 180.0, -10.0, float("nan")])
def test_from_fov_rejects_impossible_fields_of_view(fov):
    with pytest.raises(CameraError, match="fov_y_deg"):
        CameraIntrinsics.from_fov(640, 480, fov)


# ---------------------------------------------------------------------------------------------
# look_at


@pytest.mark.parametrize(
    "eye, target",
    [
        ((0.5, 0.3, 0.6), (0.0, 0.0, 0.0)),
        ((-0.2, 0.4, 0.1), (0.05, -0.02, 0.03)),
        ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # horizontal view
    ],
)
def test_look_at_is_opencv_and_optical_axis_hits_target(eye, target):
    T = look_at(eye, target)
    assert_rigid(T)
    np.testing.assert_allclose(T[:3, 3], eye)
    p = point_in_camera(T, target)
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-12)  # on the optical axis ...
    assert p[2] == pytest.approx(np.linalg.norm(np.subtract(target, eye)))  # ... in front
    # x (image right) is horizontal, and world up points to the image top (-y)
    assert T[2, 0] == pytest.approx(0.0, abs=1e-12)
    assert T[:3, 1] @ np.array([0, 0, 1.0]) < 0


def test_look_at_horizontal_view_right_hand():
    # Looking along world +x with z up: image right is world -y, image down is world -z.
    T = look_at((0, 0, 0), (1, 0, 0))
    np.testing.assert_allclose(T[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)


@pytest.mark.parametrize("eye", [(0.0, 0.0, 0.7), (0.0, 0.0, -0.7)])
def test_look_at_with_up_parallel_to_view_is_handled(eye):
    T = look_at(eye, (0, 0, 0))
    assert_rigid(T)
    np.testing.assert_allclose(point_in_camera(T, (0, 0, 0)), [0, 0, 0.7], atol=1e-12)
    if eye[2] > 0:  # image top faces world +y
        assert T[:3, 1] @ np.array([0, 1.0, 0]) < -0.99


def test_look_at_rejects_degenerate_input():
    with pytest.raises(CameraError, match="coincide"):
        look_at((1, 2, 3), (1, 2, 3))
    with pytest.raises(CameraError, match="up_world"):
        look_at((1, 0, 0), (0, 0, 0), (0, 0, 0))
    with pytest.raises(CameraError, match="finite"):
        look_at((np.nan, 0, 0), (0, 0, 0))


def test_pose_on_sphere_is_continuous_at_the_zenith():
    target = np.array([0.01, -0.02, 0.0])
    for azimuth in (0.0, 37.0, 200.0):
        near = camera_pose_on_sphere(target, 0.6, 89.99, azimuth)
        top = camera_pose_on_sphere(target, 0.6, 90.0, azimuth)
        assert_rigid(top)
        np.testing.assert_allclose(near, top, atol=1e-3)
        np.testing.assert_allclose(top[:3, 3], target + [0, 0, 0.6], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# random poses


def test_sample_camera_pose_respects_ranges_and_looks_at_target():
    rng = np.random.default_rng(5)
    target = np.array([0.0, 0.0, 0.02])
    elevations, distances = [], []
    for _ in range(300):
        T = sample_camera_pose(rng, target, (0.5, 0.8), (40.0, 90.0), (0.0, 360.0))
        assert_rigid(T, atol=1e-9)
        offset = T[:3, 3] - target
        d = np.linalg.norm(offset)
        distances.append(d)
        elevations.append(math.degrees(math.asin(offset[2] / d)))
        p = point_in_camera(T, target)
        np.testing.assert_allclose(p[:2], 0.0, atol=1e-9)
        assert p[2] == pytest.approx(d)
    assert min(distances) >= 0.5 and max(distances) <= 0.8
    assert min(elevations) >= 40.0 - 1e-9 and max(elevations) <= 90.0 + 1e-9
    assert max(distances) - min(distances) > 0.25  # the whole range is used
    assert max(elevations) - min(elevations) > 40.0


def test_sample_camera_pose_azimuth_range_and_determinism():
    poses = [sample_camera_pose(np.random.default_rng(3), azimuth_range_deg=(0, 90)) for _ in "ab"]
    np.testing.assert_array_equal(poses[0], poses[1])
    rng = np.random.default_rng(4)
    for _ in range(50):
        eye = sample_camera_pose(rng, elevation_range_deg=(10, 60), azimuth_range_deg=(0, 90))[
            :3, 3
        ]
        assert eye[0] >= -1e-12 and eye[1] >= -1e-12


@pytest.mark.parametrize(
    "kwargs",
    [
        {"distance_range_m": (0.8, 0.5)},
        {"distance_range_m": (0.0, 0.5)},
        {"elevation_range_deg": (40, 100)},
        {"azimuth_range_deg": (0, float("nan"))},
    ],
)
def test_sample_camera_pose_rejects_bad_ranges(kwargs):
    with pytest.raises(CameraError):
        sample_camera_pose(np.random.default_rng(0), **kwargs)


# ---------------------------------------------------------------------------------------------
# (de)projection


def test_deproject_project_round_trip():
    K = CameraIntrinsics(width=40, height=30, fx=35.0, fy=36.0, cx=19.2, cy=14.7)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 1.5, size=K.shape).astype(np.float32)
    depth[rng.random(K.shape) < 0.2] = 0.0
    depth[0, 0], depth[1, 1], depth[2, 2] = np.nan, np.inf, -1.0
    points, index = deproject(depth, K)
    valid = np.isfinite(depth) & (depth > 0)
    assert len(points) == valid.sum()
    np.testing.assert_array_equal(index, np.flatnonzero(valid))
    np.testing.assert_allclose(points[:, 2], depth.ravel()[index])
    uv = project(points, K)
    np.testing.assert_allclose(uv[:, 0], index % K.width, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], index // K.width, atol=1e-9)


def test_pixel_rays_match_deprojection_of_unit_depth():
    K = CameraIntrinsics(width=8, height=6, fx=10.0, fy=11.0, cx=3.5, cy=2.5)
    points, _ = deproject(np.ones(K.shape), K)
    np.testing.assert_allclose(pixel_rays_cam(K), points)


def test_project_marks_points_behind_the_camera():
    uv = project(np.array([[0.0, 0.0, 1.0], [0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]), CameraIntrinsics())
    np.testing.assert_allclose(uv[0], [319.5, 239.5])
    assert np.isnan(uv[1:]).all()


def test_deproject_checks_the_image_shape():
    with pytest.raises(CameraError, match="shape"):
        deproject(np.ones((10, 10)), CameraIntrinsics())


@probe_group
def test_camera_module_is_numpy_only():
    forbidden = {"torch", "pybullet", "trimesh", "hydra", "rerun"}
    assert not (forbidden & packages_loaded_by("graspnet2.geometry.camera", forbidden))
