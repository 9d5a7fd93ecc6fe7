"""Tests for graspnet2.sim.render and graspnet2.sim.observe: depth and segment images of box scenes
checked against the exact geometry, the OpenGL camera matrices, cropping and the noise model."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from graspnet2.geometry.camera import (
    CameraError,
    CameraIntrinsics,
    deproject,
    look_at,
    project,
    transform_points,
)
from graspnet2.sim import (
    GROUND_ID,
    NOTHING_ID,
    DepthNoiseConfig,
    ObserveConfig,
    RenderConfig,
    SimConfigError,
    make_renderer,
    observe,
    render_depth,
)
from graspnet2.sim.render import opengl_projection_matrix, opengl_view_matrix

K = CameraIntrinsics()
BOX_EXTENTS = (0.08, 0.06, 0.04)


def _pose(t, yaw=0.0) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def _box_scene(center_xy=(0.02, -0.01), yaw=0.3):
    box = trimesh.creation.box(extents=BOX_EXTENTS)
    return [(box, _pose((*center_xy, BOX_EXTENTS[2] / 2), yaw))]


CAMERA = look_at((0.35, -0.25, 0.45), (0.0, 0.0, 0.0))


def _points_world(image, T_world_cam):
    points, pixel = deproject(image.depth, K)
    return transform_points(T_world_cam, points), image.segment.reshape(-1)[pixel]


def _box_distance(scene, k, points_world) -> np.ndarray:
    mesh, T = scene[k]
    local = transform_points(np.linalg.inv(T), points_world)
    return np.abs(trimesh.proximity.signed_distance(mesh, local))


def _check_geometry(scene, image, T_world_cam, tol_m):
    points, segment = _points_world(image, T_world_cam)
    on_box = points[segment == 0]
    on_ground = points[segment == GROUND_ID]
    assert len(on_box) > 1000 and len(on_ground) > 100_000
    assert np.abs(on_ground[:, 2]).max() < tol_m
    sample = on_box[np.random.default_rng(0).choice(len(on_box), 500, replace=False)]
    assert _box_distance(scene, 0, sample).max() < tol_m


@pytest.fixture(scope="module")
def embree_image():
    return render_depth(_box_scene(), CAMERA, K, RenderConfig(backend="embree"))


# ---------------------------------------------------------------------------------------------
# rendering


def test_embree_depth_lies_on_the_box_and_ground(embree_image):
    image = embree_image
    assert image.depth.shape == (480, 640) and image.depth.dtype == np.float32
    assert image.segment.dtype == np.int16
    assert set(np.unique(image.segment)) == {GROUND_ID, 0}
    _check_geometry(_box_scene(), image, CAMERA, tol_m=1e-6)


def test_segment_ids_at_known_pixels(embree_image):
    scene = _box_scene()
    top_center = transform_points(scene[0][1], np.array([[0.0, 0.0, BOX_EXTENTS[2] / 2]]))
    ground_point = np.array([[-0.08, 0.08, 0.0]])
    uv = project(transform_points(np.linalg.inv(CAMERA), np.vstack([top_center, ground_point])), K)
    (u0, v0), (u1, v1) = np.round(uv).astype(int)
    assert embree_image.segment[v0, u0] == 0
    assert embree_image.segment[v1, u1] == GROUND_ID
    expected = np.linalg.norm(top_center[0] - CAMERA[:3, 3])  # roughly: depth < distance
    assert 0 < embree_image.depth[v0, u0] <= expected


def test_tiny_renderer_agrees_within_a_millimetre(embree_image):
    scene = _box_scene()
    image = render_depth(scene, CAMERA, K, RenderConfig(backend="tiny"))
    _check_geometry(scene, image, CAMERA, tol_m=1e-3)
    assert (image.segment == embree_image.segment).mean() > 0.995


def test_egl_renderer_agrees_within_a_millimetre():
    """In a subprocess: a missing EGL stack can crash the process instead of raising."""
    code = textwrap.dedent(
        """
        import numpy as np, trimesh
        from graspnet2.geometry.camera import CameraIntrinsics, look_at
        from graspnet2.sim import RenderConfig, render_depth
        box = trimesh.creation.box(extents=(0.08, 0.06, 0.04))
        T = np.eye(4); T[:3, 3] = (0.02, -0.01, 0.02)
        cam = look_at((0.35, -0.25, 0.45), (0.0, 0.0, 0.0))
        K = CameraIntrinsics()
        scene = [(box, T)]
        a = render_depth(scene, cam, K, RenderConfig(backend="egl"))
        b = render_depth(scene, cam, K, RenderConfig(backend="embree"))
        both = (a.depth > 0) & (b.depth > 0)
        print("RESULT", float(np.abs(a.depth - b.depth)[both].max()),
              float((a.segment == b.segment).mean()), int(both.sum()))
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT")]
    if proc.returncode != 0 or not lines:
        pytest.skip(f"EGL rendering unavailable here (exit {proc.returncode})")
    max_diff, agreement, count = (float(x) for x in lines[-1].split()[1:])
    assert count > 300_000
    assert max_diff < 2e-3 and agreement > 0.999


def test_segment_ids_follow_the_scene_order():
    scene = _box_scene((-0.05, 0.0), 0.0) + _box_scene((0.06, 0.03), 0.5)
    image = render_depth(scene, look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0)), K)
    assert set(np.unique(image.segment)) == {GROUND_ID, 0, 1}
    top = look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0))
    points, segment = _points_world(image, top)
    for k in (0, 1):
        assert _box_distance(scene, k, points[segment == k][::20]).max() < 1e-6


def test_pixels_that_see_nothing_have_zero_depth():
    # A horizontal view: the upper half of the image is sky.
    T = look_at((-0.5, 0.0, 0.3), (0.5, 0.0, 0.3))
    image = render_depth(_box_scene(), T, K)
    sky = image.segment[:200]
    assert (sky == NOTHING_ID).all() and (image.depth[:200] == 0).all()
    assert (image.segment[-50:] == GROUND_ID).all()
    # ground beyond max_depth_m reads as nothing too
    assert (image.depth[image.segment == GROUND_ID] <= RenderConfig().max_depth_m).all()
    near_horizon = image.segment[240:260]
    assert (near_horizon == NOTHING_ID).any()


def test_max_depth_cuts_far_surfaces():
    T = look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0))
    image = render_depth(_box_scene(), T, K, RenderConfig(max_depth_m=0.68))
    assert set(np.unique(image.segment)) == {NOTHING_ID, 0}
    assert image.depth[image.segment == 0].min() == pytest.approx(0.66, abs=1e-6)


def test_empty_scene_renders_the_ground_only():
    image = render_depth([], CAMERA, K)
    assert set(np.unique(image.segment)) == {GROUND_ID}
    points, _ = _points_world(image, CAMERA)
    assert np.abs(points[:, 2]).max() < 1e-6


def test_opengl_matrices_match_the_pinhole_projection():
    K2 = CameraIntrinsics(width=320, height=200, fx=300.0, fy=310.0, cx=150.3, cy=104.8)
    T = look_at((0.3, 0.2, 0.5), (0.0, 0.01, 0.0))
    rng = np.random.default_rng(0)
    points_cam = np.column_stack([rng.uniform(-0.2, 0.2, (50, 2)), rng.uniform(0.3, 1.0, 50)])
    points_world = transform_points(T, points_cam)
    view = np.array(opengl_view_matrix(T)).reshape(4, 4).T
    proj = np.array(opengl_projection_matrix(K2, 0.02, 6.0)).reshape(4, 4).T
    clip = (proj @ view @ np.column_stack([points_world, np.ones(50)]).T).T
    ndc = clip[:, :3] / clip[:, 3:]
    u = (ndc[:, 0] + 1) / 2 * K2.width - 0.5
    v = (1 - ndc[:, 1]) / 2 * K2.height - 0.5
    np.testing.assert_allclose(np.column_stack([u, v]), project(points_cam, K2), atol=1e-9)
    depth_buffer = (ndc[:, 2] + 1) / 2
    near, far = 0.02, 6.0
    linear = far * near / (far - (far - near) * depth_buffer)
    np.testing.assert_allclose(linear, points_cam[:, 2], rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs", [{"backend": "optix"}, {"max_depth_m": 0.0}, {"near_m": 5.0}, {"near_m": np.nan}]
)
def test_invalid_render_config_raises(kwargs):
    with pytest.raises(SimConfigError):
        RenderConfig(**kwargs)


def test_render_rejects_a_bad_camera_pose():
    bad = CAMERA.copy()
    bad[:3, :3] *= 2.0
    with make_renderer(_box_scene()) as renderer, pytest.raises(CameraError):
        renderer.render(bad, K)


# ---------------------------------------------------------------------------------------------
# observations


def test_observe_crops_to_the_tote_and_keeps_exact_geometry():
    scene = _box_scene()
    obs = observe(scene, CAMERA, K)
    assert obs.points_world.dtype == np.float32 and obs.segment.dtype == np.int16
    assert obs.points_world.shape == (len(obs), 3) and obs.segment.shape == (len(obs),)
    assert np.abs(obs.points_world[:, :2]).max() <= 0.1
    assert set(np.unique(obs.segment)) == {GROUND_ID, 0}
    box = obs.points_world[obs.segment == 0].astype(np.float64)
    assert _box_distance(scene, 0, box[::10]).max() < 1e-6
    assert np.abs(obs.points_world[obs.segment == GROUND_ID, 2]).max() < 1e-6
    # the crop keeps every in-tote pixel of the render
    full = render_depth(scene, CAMERA, K)
    points, segment = _points_world(full, CAMERA)
    inside = (np.abs(points[:, 0]) <= 0.1) & (np.abs(points[:, 1]) <= 0.1)
    assert len(obs) == inside.sum()
    np.testing.assert_array_equal(obs.segment, segment[inside])


def test_observe_cuts_an_object_that_crosses_the_tote_edge():
    scene = _box_scene(center_xy=(0.09, 0.0), yaw=0.0)
    obs = observe(scene, look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0)), K)
    box = obs.points_world[obs.segment == 0]
    assert len(box) > 100
    assert box[:, 0].max() <= 0.1 and box[:, 0].min() < 0.06
    image = render_depth(scene, look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0)), K)
    points, segment = _points_world(image, look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0)))
    assert (points[segment == 0, 0] > 0.11).any()  # the render saw the part that was cut


def test_observe_reuses_a_renderer():
    scene = _box_scene()
    with make_renderer(scene) as renderer:
        a = observe(renderer, CAMERA, K)
    b = observe(scene, CAMERA, K)
    np.testing.assert_array_equal(a.points_world, b.points_world)
    np.testing.assert_array_equal(a.segment, b.segment)


def test_noise_is_off_by_default_and_reproducible_when_on():
    assert not ObserveConfig().noise.enabled
    scene = _box_scene()
    exact = observe(scene, CAMERA, K, rng=np.random.default_rng(0))
    config = ObserveConfig(noise=DepthNoiseConfig(enabled=True, dropout_fraction=0.1))
    noisy = [observe(scene, CAMERA, K, config, np.random.default_rng(7)) for _ in range(2)]
    np.testing.assert_array_equal(noisy[0].points_world, noisy[1].points_world)
    assert 0.85 * len(exact) < len(noisy[0]) < 0.95 * len(exact)
    ground = noisy[0].points_world[noisy[0].segment == GROUND_ID, 2]
    assert 0.0003 < ground.std() < 0.003  # about 1 mm at 0.6 m
    with pytest.raises(SimConfigError, match="rng"):
        observe(scene, CAMERA, K, config)


@pytest.mark.parametrize(
    "kwargs", [{"sigma_m": -1.0}, {"dropout_fraction": 1.0}, {"sigma_per_m2": np.inf}]
)
def test_invalid_noise_config_raises(kwargs):
    with pytest.raises(SimConfigError):
        DepthNoiseConfig(**kwargs)


def test_observe_config_validation_and_replace():
    with pytest.raises(SimConfigError, match="tote_size_m"):
        ObserveConfig(tote_size_m=0.0)
    cfg = replace(ObserveConfig(), tote_size_m=0.3)
    assert cfg.render.backend == "embree"
