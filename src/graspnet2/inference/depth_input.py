"""Real depth input (paper VI.B): depth image -> scene-frame cloud like the training clouds.

``cloud_from_depth`` applies the paper's pre-processing of sensor data:

1. deproject the valid pixels (``geometry.camera.deproject``; 0, NaN and out-of-range depths
   are skipped);
2. find the ground plane with RANSAC (``inference/ransac.py``, 5 mm threshold, seeded) on a
   voxel-downsampled copy, then refit it by least squares to every full-resolution point within
   the threshold;
3. build the scene frame (``T_scene_cam``): z = the plane normal, pointing to the camera's side;
   x = the camera's image-right axis projected onto the plane (y = z x x); origin (by default,
   ``origin="above_plane"``) = the centre of what stands on the plane: the middle of the
   5-95 % range, along x and y, of the points 1 cm to 0.5 m above it, so that the objects sit
   in the middle of the crop as the tote does in training (a camera is rarely aimed exactly
   at them). ``"optical_axis"``: where the optical axis (the ray through the principal point)
   meets the plane, the centre of the training cameras' view; ``"centroid"``: the projection
   of the mean of all the points above the plane. With too few points above the plane the
   default falls back to the optical axis;
4. crop to |x|, |y| < 0.2 m (paper VI.B 3) and drop points more than a few mm below the plane.

open3d is imported only when a plane is searched for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspnet2.geometry.camera import CameraIntrinsics, deproject
from graspnet2.inference.errors import DepthInputError, InferenceConfigError
from graspnet2.inference.ransac import ransac_plane
from graspnet2.validation import checked, frozen_config

ORIGINS = ("above_plane", "optical_axis", "centroid")


@frozen_config(InferenceConfigError, prefix="DepthInputConfig.", types=True)
class DepthInputConfig:
    """Turning a depth image into a scene cloud (metres).

    Attributes:
        depth_scale_m: metres per unit of an integer (e.g. uint16 millimetre) image.
        min_depth_m: depths below this are dropped (sensor minimum range).
        max_depth_m: depths beyond this are dropped.
        max_float_depth_m: a float image whose median depth exceeds this is taken to be in
            millimetres (an error: convert it, or pass the integer image).
        voxel_size_m: voxel of the downsampled copy RANSAC runs on (0: full resolution).
        plane_distance_m: RANSAC inlier distance (paper: the ground plane; 5 mm).
        ransac_n: points per RANSAC hypothesis.
        num_iterations: RANSAC iterations.
        seed: seed of the RANSAC sampler (``inference/ransac.py``: the same plane every run).
        min_plane_fraction: the plane must hold at least this fraction of the downsampled points.
        min_plane_points: and at least this many of them.
        origin: ``"above_plane"``, ``"optical_axis"`` or ``"centroid"`` (module docstring).
        object_min_height_m: ``"above_plane"`` centres on points at least this high above the
            plane (clear of its noise) ...
        object_max_height_m: ... and at most this high (not the walls and furniture behind).
        min_object_points: fewer such points: the optical-axis origin instead.
        crop_half_extent_m: keep |x|, |y| < this in the scene frame (paper: 0.2); None: no crop.
        below_plane_m: drop points more than this below the plane.
    """

    depth_scale_m: float = checked(0.001, gt=0)
    min_depth_m: float = checked(0.05, ge=0, lt="max_depth_m")
    max_depth_m: float = checked(3.0, gt=0)
    max_float_depth_m: float = checked(20.0, gt=0)
    voxel_size_m: float = checked(0.005, ge=0)
    plane_distance_m: float = checked(0.005, gt=0)
    ransac_n: int = checked(3, ge=3)
    num_iterations: int = checked(1000, ge=1)
    seed: int = 0
    min_plane_fraction: float = checked(0.05, ge=0, le=1)
    min_plane_points: int = checked(100, ge=3)
    origin: str = checked("above_plane", choices=ORIGINS)
    object_min_height_m: float = checked(0.01, ge=0, lt="object_max_height_m")
    object_max_height_m: float = checked(0.5, gt=0)
    min_object_points: int = 30
    crop_half_extent_m: float | None = checked(0.2, gt=0, finite=False)
    below_plane_m: float = checked(0.005, ge=0)


@dataclass(frozen=True, eq=False)
class SceneCloud:
    """A depth image's cloud in the scene frame.

    Attributes:
        points_scene: (N, 3) float64, metres: ground plane z = 0, z up (towards the camera).
        T_scene_cam: (4, 4) camera (OpenCV frame) pose in the scene frame.
        plane_model: (4,) ground plane (a, b, c, d) in the camera frame, a x + b y + c z + d = 0,
            (a, b, c) unit and pointing to the camera's side (d > 0).
        pixel_index: (N,) int64 flat pixel index ``v * W + u`` of each point.
        num_plane_inliers: full-resolution points within the RANSAC distance of the plane.
    """

    points_scene: np.ndarray
    T_scene_cam: np.ndarray
    plane_model: np.ndarray
    pixel_index: np.ndarray
    num_plane_inliers: int

    @property
    def T_cam_scene(self) -> np.ndarray:  # noqa: N802 (frame names)
        """(4, 4) scene frame pose in the camera frame."""
        return np.linalg.inv(self.T_scene_cam)


def depth_to_metres(depth: np.ndarray, config: DepthInputConfig) -> np.ndarray:
    """A depth image in metres (float64, 0 where there is no measurement or out of range).

    Raises:
        DepthInputError: for a non-numeric image or one that looks like millimetres.
    """
    image = np.asarray(depth)
    if image.dtype == bool or not (
        np.issubdtype(image.dtype, np.integer) or np.issubdtype(image.dtype, np.floating)
    ):
        raise DepthInputError(f"a depth image must be numeric, got dtype {image.dtype}")
    if np.issubdtype(image.dtype, np.integer):
        metres = image.astype(np.float64) * config.depth_scale_m
        unit = f"units of depth_scale_m = {config.depth_scale_m} m"
    else:
        metres = image.astype(np.float64)
        unit = "metres"
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(metres) & (metres > 0)
    if valid.any():
        median = float(np.median(metres[valid]))
        if median > config.max_float_depth_m:
            hint = (
                "divide a float image in millimetres by 1000 (or pass the uint16 image)"
                if unit == "metres"
                else "set depth_scale_m to the sensor's metres per unit"
            )
            raise DepthInputError(
                f"the median depth is {median:.4g} m when read as {unit}: this looks like "
                f"millimetres; {hint}"
            )
    with np.errstate(invalid="ignore"):
        keep = valid & (metres >= config.min_depth_m) & (metres <= config.max_depth_m)
    return np.where(keep, metres, 0.0)


# The helpers below spell (N, 3) x (3, 3) products out per coordinate: numpy hands a matmul to
# a multi-threaded BLAS, which on a small shared machine was ~10x slower for 300k points.


def _columns(points: np.ndarray) -> list[np.ndarray]:
    return [points[:, i] for i in range(3)]


def signed_distance(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """(N,) signed distance of points to the plane (a, b, c, d) with unit (a, b, c)."""
    x, y, z = _columns(points)
    return x * plane[0] + y * plane[1] + z * plane[2] + plane[3]


def rigid_transform(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """(N, 3) points_a = R points_b + t for a (4, 4) T_a_b (float64)."""
    x, y, z = _columns(np.asarray(points_b, dtype=np.float64))
    out = np.empty((len(x), 3))
    for i in range(3):
        out[:, i] = x * T_a_b[i, 0] + y * T_a_b[i, 1] + z * T_a_b[i, 2] + T_a_b[i, 3]
    return out


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through (M, 3) points: unit normal n and offset d, n.x + d = 0.

    The normal is the eigenvector of the smallest eigenvalue of the points' covariance.
    """
    centred = [c - c.mean() for c in _columns(points)]
    cov = np.array([[float((a * b).sum()) for b in centred] for a in centred])
    normal = np.linalg.eigh(cov)[1][:, 0]
    centre = points.mean(axis=0)
    return normal, -float(normal[0] * centre[0] + normal[1] * centre[1] + normal[2] * centre[2])


def ground_plane(points_cam: np.ndarray, config: DepthInputConfig) -> tuple[np.ndarray, int]:
    """The dominant plane of a camera-frame cloud, oriented towards the camera.

    Returns:
        plane (4,) (a, b, c, d) with unit (a, b, c) and d > 0 (the camera, at the origin, is on
        the positive side), and the number of full-resolution inliers.

    Raises:
        DepthInputError: when no plane holds enough points.
    """
    try:
        import open3d as o3d
    except ImportError as exc:  # e.g. libusb-1.0 missing (docs/inference.md)
        raise DepthInputError(
            f"the ground-plane search needs open3d, which fails to import: {exc}"
        ) from exc
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_cam))
    if config.voxel_size_m > 0:
        cloud = cloud.voxel_down_sample(config.voxel_size_m)
    count = len(cloud.points)
    needed = max(config.min_plane_points, int(math.ceil(config.min_plane_fraction * count)))
    if count < max(config.ransac_n, config.min_plane_points):
        raise DepthInputError(
            f"no ground plane found: only {count} points after {config.voxel_size_m} m voxel "
            "downsampling; is the depth image empty or its range limits too tight?"
        )
    # open3d's segment_plane is not deterministic despite its seed (inference/ransac.py)
    downsampled = np.asarray(cloud.points)
    model, num_inliers = ransac_plane(
        downsampled,
        config.plane_distance_m,
        config.ransac_n,
        config.num_iterations,
        np.random.default_rng(int(config.seed)),
    )
    if num_inliers < needed:
        raise DepthInputError(
            f"no ground plane found: the best plane holds {num_inliers} of {count} downsampled "
            f"points (need {needed}); the camera must see the surface the objects stand on"
        )
    scale = float(np.linalg.norm(model[:3]))
    plane = np.asarray(model, dtype=np.float64) / scale
    near = np.abs(signed_distance(points_cam, plane)) < config.plane_distance_m
    if near.sum() >= 3:
        refined, refined_offset = fit_plane(points_cam[near])
        if refined @ plane[:3] < 0:
            refined, refined_offset = -refined, -refined_offset
        plane = np.append(refined, refined_offset)
        near = np.abs(signed_distance(points_cam, plane)) < config.plane_distance_m
    if plane[3] < 0:
        plane = -plane
    return plane, int(near.sum())


def scene_frame(plane: np.ndarray, points_cam: np.ndarray, config: DepthInputConfig) -> np.ndarray:
    """(4, 4) T_cam_scene for a plane oriented towards the camera (see the module docstring).

    Raises:
        DepthInputError: when the optical axis does not meet the plane in front of the camera
            (use ``origin="centroid"``).
    """
    normal, offset = plane[:3], float(plane[3])
    x_axis = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    if np.linalg.norm(x_axis) < 1e-3:  # the image's x axis is the plane normal: use y
        x_axis = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(normal, x_axis)
    origin = None
    if config.origin == "above_plane":
        height = signed_distance(points_cam, plane)
        objects = points_cam[
            (height >= config.object_min_height_m) & (height <= config.object_max_height_m)
        ]
        if len(objects) >= config.min_object_points:
            # the middle of the objects' 5-95 % extent in the plane, on the plane
            a = objects @ x_axis
            b = objects @ y_axis
            a_lo, a_hi = np.percentile(a, [5.0, 95.0])
            b_lo, b_hi = np.percentile(b, [5.0, 95.0])
            foot = -offset * normal  # the plane point nearest the camera
            origin = (
                foot
                + (0.5 * (a_lo + a_hi) - foot @ x_axis) * x_axis
                + (0.5 * (b_lo + b_hi) - foot @ y_axis) * y_axis
            )
    if config.origin == "optical_axis" or (config.origin == "above_plane" and origin is None):
        along = float(normal[2])  # n . (0, 0, 1)
        if along > -1e-3:
            raise DepthInputError(
                "the optical axis does not meet the ground plane in front of the camera (it "
                "looks along or away from the plane) and nothing stands on the plane: use "
                "origin='centroid'"
            )
        origin = np.array([0.0, 0.0, -offset / along])
    elif config.origin == "centroid":
        above = points_cam[signed_distance(points_cam, plane) > config.plane_distance_m]
        centre = (above if len(above) else points_cam).mean(axis=0)
        origin = centre - (centre @ normal + offset) * normal
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x_axis, y_axis, normal, origin
    return T


def cloud_from_depth(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics | None,
    config: DepthInputConfig | None = None,
) -> SceneCloud:
    """A depth image as a scene-frame cloud (paper VI.B 1-3; see the module docstring).

    Args:
        depth: (H, W) depth along the optical axis: float metres, or integers in units of
            ``config.depth_scale_m`` (e.g. uint16 millimetres); 0 or NaN = no measurement.
        intrinsics: the camera that took the image.
        config: range limits, RANSAC, scene origin and crop.

    Returns:
        The cropped cloud, the camera pose in the scene frame and the plane.

    Raises:
        DepthInputError: missing intrinsics, wrong image shape, millimetres in a float image,
            no ground plane, or nothing left after the crop.
    """
    config = config or DepthInputConfig()
    if intrinsics is None:
        raise DepthInputError(
            "a depth image needs the camera intrinsics (width, height, fx, fy, cx, cy in "
            "pixels): pass a CameraIntrinsics (CLI: intrinsics=FILE.json or camera.fx=... )"
        )
    if not isinstance(intrinsics, CameraIntrinsics):
        raise DepthInputError(
            f"intrinsics must be a CameraIntrinsics, got {type(intrinsics).__name__}"
        )
    image = np.asarray(depth)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.shape != intrinsics.shape:
        hint = " (transposed?)" if image.shape == intrinsics.shape[::-1] else ""
        raise DepthInputError(
            f"the depth image has shape {image.shape}{hint} but the intrinsics describe a "
            f"{intrinsics.width} x {intrinsics.height} camera, i.e. (H, W) = {intrinsics.shape}"
        )
    metres = depth_to_metres(image, config)
    points_cam, pixel_index = deproject(metres, intrinsics)
    if len(points_cam) < config.min_plane_points:
        raise DepthInputError(
            f"only {len(points_cam)} pixels have a depth within [{config.min_depth_m}, "
            f"{config.max_depth_m}] m: no ground plane can be found"
        )
    plane, num_inliers = ground_plane(points_cam, config)
    T_cam_scene = scene_frame(plane, points_cam, config)
    T_scene_cam = np.linalg.inv(T_cam_scene)
    points = rigid_transform(T_scene_cam, points_cam)
    keep = points[:, 2] >= -config.below_plane_m
    if config.crop_half_extent_m is not None:
        half = config.crop_half_extent_m
        keep &= (np.abs(points[:, 0]) < half) & (np.abs(points[:, 1]) < half)
    if not keep.any():
        raise DepthInputError(
            f"no points are left inside |x|, |y| < {config.crop_half_extent_m} m of the scene "
            "origin: aim the camera at the workspace, use origin='centroid', or widen the crop"
        )
    return SceneCloud(points[keep], T_scene_cam, plane, pixel_index[keep], num_inliers)
