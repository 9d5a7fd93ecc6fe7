"""cloud_from_depth: ground plane, scene frame and crop recovered from rendered depth images."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.data.transforms import PreprocessConfig
from graspnet2.geometry.camera import CameraIntrinsics, deproject, look_at, transform_points
from graspnet2.inference import (
    DepthInputConfig,
    DepthInputError,
    GraspPredictor,
    PredictorConfig,
    cloud_from_depth,
)
from graspnet2.inference.depth_input import fit_plane

pytest.importorskip("open3d", exc_type=ImportError)
trimesh = pytest.importorskip("trimesh")

INTRINSICS = CameraIntrinsics.from_fov(320, 240, 45.0)
BOX_EXTENTS = (0.04, 0.06, 0.05)
BOX_CENTRE = (0.03, -0.02, 0.025)  # standing on the ground z = 0


@pytest.fixture(scope="module")
def view():
    """A box on the ground seen from above and aside; the optical axis hits the world origin."""
    from graspnet2.sim.render import render_depth

    box = trimesh.creation.box(extents=BOX_EXTENTS)
    T_world_box = np.eye(4)
    T_world_box[:3, 3] = BOX_CENTRE
    T_world_cam = look_at([0.3, -0.2, 0.5], [0.0, 0.0, 0.0])
    image = render_depth([(box, T_world_box)], T_world_cam, INTRINSICS)
    return image, T_world_cam


def expected_T_world_scene(T_world_cam: np.ndarray, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The documented frame: z up, x = the camera's x projected on the ground, origin given."""
    x = np.array([T_world_cam[0, 0], T_world_cam[1, 0], 0.0])
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


def test_ground_plane_and_scene_frame_are_recovered(view) -> None:
    image, T_world_cam = view
    scene = cloud_from_depth(image.depth, INTRINSICS, DepthInputConfig(origin="optical_axis"))
    # the ground z_world = 0 in the camera frame: row 2 of R_world_cam, offset = camera height
    plane = np.append(T_world_cam[2, :3], T_world_cam[2, 3])
    np.testing.assert_allclose(scene.plane_model, plane, atol=2e-5)
    T_scene_world = np.linalg.inv(expected_T_world_scene(T_world_cam))
    np.testing.assert_allclose(scene.T_scene_cam, T_scene_world @ T_world_cam, atol=2e-5)
    # every point maps back to its known world position (up to the documented frame)
    points_cam, pixel = deproject(image.depth, INTRINSICS)
    by_pixel = dict(zip(pixel.tolist(), range(len(pixel)), strict=True))
    rows = np.array([by_pixel[i] for i in scene.pixel_index.tolist()])
    points_world = transform_points(T_world_cam, points_cam[rows])
    np.testing.assert_allclose(
        scene.points_scene, transform_points(T_scene_world, points_world), atol=5e-5
    )
    # ground at z = 0, the box top at its height, all inside the crop
    segment = image.segment.reshape(-1)[scene.pixel_index]
    np.testing.assert_allclose(scene.points_scene[segment == -1, 2], 0.0, atol=5e-5)
    top = scene.points_scene[segment == 0]
    assert top[:, 2].max() == pytest.approx(BOX_EXTENTS[2], abs=5e-5)
    assert np.all(np.abs(scene.points_scene[:, :2]) < 0.2)
    assert scene.num_plane_inliers > 0.5 * len(scene.points_scene)


def test_uint16_millimetres_give_the_same_scene(view) -> None:
    image, _ = view
    metres = cloud_from_depth(image.depth, INTRINSICS)
    millimetres = np.round(image.depth * 1000.0).astype(np.uint16)
    scene = cloud_from_depth(millimetres, INTRINSICS, DepthInputConfig(depth_scale_m=0.001))
    np.testing.assert_allclose(scene.T_scene_cam, metres.T_scene_cam, atol=2e-3)
    assert abs(len(scene.points_scene) - len(metres.points_scene)) < 0.01 * len(metres.points_scene)


def test_centroid_origin_and_crop(view) -> None:
    image, T_world_cam = view
    scene = cloud_from_depth(image.depth, INTRINSICS, DepthInputConfig(origin="centroid"))
    # the origin is under the visible box surface, near the box centre
    T_world_scene = T_world_cam @ np.linalg.inv(scene.T_scene_cam)
    assert T_world_scene[2, 3] == pytest.approx(0.0, abs=1e-4)
    assert np.linalg.norm(T_world_scene[:2, 3] - BOX_CENTRE[:2]) < 0.02
    small = cloud_from_depth(image.depth, INTRINSICS, DepthInputConfig(crop_half_extent_m=0.05))
    assert np.all(np.abs(small.points_scene[:, :2]) < 0.05)
    everything = cloud_from_depth(
        image.depth, INTRINSICS, DepthInputConfig(crop_half_extent_m=None)
    )
    assert len(everything.points_scene) > len(small.points_scene)


def test_points_below_the_plane_are_dropped(view) -> None:
    image, _ = view
    depth = image.depth.copy()
    depth[100:110, 100:110] += 0.05  # a hole 5 cm deep in the ground
    scene = cloud_from_depth(depth, INTRINSICS)
    assert scene.points_scene[:, 2].min() >= -0.005


def test_predict_depth_returns_scene_grasps(view) -> None:
    from tests.unit.test_inference import StandInNet

    image, _ = view
    # unfiltered: the stand-in network's grasps need not pass the default depth/collision filters
    predictor = GraspPredictor(
        StandInNet(),
        PredictorConfig(
            preprocess=PreprocessConfig(num_points=512),
            min_depth_m=None,
            collision_check=False,
            nms=False,
        ),
    )
    grasps, scene = predictor.predict_depth(image.depth, INTRINSICS)
    assert len(grasps) > 0 and grasps.frame == "scene"
    in_camera = grasps.transformed(np.linalg.inv(scene.T_scene_cam), "camera")
    assert np.all(in_camera.points[:, 2] > 0)  # in front of the camera


def test_depth_errors(view) -> None:
    image, _ = view
    with pytest.raises(DepthInputError, match="intrinsics"):
        cloud_from_depth(image.depth, None)
    with pytest.raises(DepthInputError, match="transposed"):
        cloud_from_depth(image.depth.T, INTRINSICS)
    with pytest.raises(DepthInputError, match="millimetres"):
        cloud_from_depth(image.depth * 1000.0, INTRINSICS)
    with pytest.raises(DepthInputError, match="only 0 pixels"):
        cloud_from_depth(np.zeros(INTRINSICS.shape, np.float32), INTRINSICS)
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.4, 1.6, INTRINSICS.shape).astype(np.float32)
    with pytest.raises(DepthInputError, match="no ground plane"):
        cloud_from_depth(noise, INTRINSICS)
    assert issubclass(DepthInputError, ValueError)


def test_a_horizontal_optical_axis_needs_the_centroid_origin() -> None:
    from graspnet2.sim.render import render_depth

    box = trimesh.creation.box(extents=BOX_EXTENTS)
    T_world_box = np.eye(4)
    T_world_box[:3, 3] = (0.5, 0.0, 0.025)
    T_world_cam = look_at([0.0, 0.0, 0.3], [1.0, 0.0, 0.3])  # along the ground
    depth = render_depth([(box, T_world_box)], T_world_cam, INTRINSICS).depth
    config = DepthInputConfig(origin="optical_axis", crop_half_extent_m=None)
    with pytest.raises(DepthInputError, match="origin='centroid'"):
        cloud_from_depth(depth, INTRINSICS, config)
    scene = cloud_from_depth(depth, INTRINSICS, DepthInputConfig(origin="centroid"))
    assert len(scene.points_scene) > 0
    # the box is out of view: the default finds nothing on the plane to centre on either
    with pytest.raises(DepthInputError, match="nothing stands on the plane"):
        cloud_from_depth(depth, INTRINSICS)


def test_the_default_origin_centres_an_object_off_the_optical_axis() -> None:
    # a tall box (a mustard bottle's size) 0.19 m from where the optical axis meets the ground:
    # the optical-axis crop cuts it, the default centres the crop on it
    from graspnet2.sim.render import render_depth

    extents, centre = (0.06, 0.09, 0.19), np.array([0.16, 0.10, 0.095])
    box = trimesh.creation.box(extents=extents)
    T_world_box = np.eye(4)
    T_world_box[:3, 3] = centre
    T_world_cam = look_at([0.45, -0.45, 0.6], [0.0, 0.0, 0.0])
    intrinsics = CameraIntrinsics.from_fov(640, 480, 60.0)
    image = render_depth([(box, T_world_box)], T_world_cam, intrinsics)
    box_pixels = int((image.segment == 0).sum())

    def kept(scene) -> float:
        segment = image.segment.reshape(-1)[scene.pixel_index]
        return float((segment == 0).sum()) / box_pixels

    axis = cloud_from_depth(image.depth, intrinsics, DepthInputConfig(origin="optical_axis"))
    default = cloud_from_depth(image.depth, intrinsics)
    assert kept(axis) < 0.9
    assert kept(default) == 1.0
    T_world_scene = T_world_cam @ np.linalg.inv(default.T_scene_cam)
    assert T_world_scene[2, 3] == pytest.approx(0.0, abs=1e-4)  # on the ground
    # the visible faces' footprint: within 2 cm of the box centre
    assert np.linalg.norm(T_world_scene[:2, 3] - centre[:2]) < 0.02
    # the training crop (|x|, |y| < 0.1 m) keeps the whole object too
    small = cloud_from_depth(image.depth, intrinsics, DepthInputConfig(crop_half_extent_m=0.1))
    assert kept(small) == 1.0


def test_fit_plane_is_exact_on_a_plane(rng) -> None:
    normal = np.array([0.2, -0.3, 0.9])
    normal /= np.linalg.norm(normal)
    basis = np.linalg.svd(normal[None])[2][1:]
    points = rng.normal(size=(200, 2)) @ basis + 0.4 * normal
    n, d = fit_plane(points)
    assert abs(n @ normal) == pytest.approx(1.0)
    np.testing.assert_allclose(points @ n + d, 0.0, atol=1e-12)
