"""Pinhole cameras: intrinsics, look-at poses, random poses around the tote, (de)projection.

Conventions (numpy only, metres and degrees where stated):

* Camera frame: OpenCV. +x right in the image, +y down in the image, +z forward along the
  optical axis. A point ``points_cam = (x, y, z)`` with ``z > 0`` is in front of the camera.
* ``T_world_cam`` (4, 4) maps camera-frame coordinates into the world frame; its third column is
  the optical axis in the world, its fourth the camera centre (eye).
* Pixels: ``(u, v)`` = (column, row); the centre of pixel (u, v) is at the integer coordinates
  (u, v) (OpenCV), so a centred principal point is ``((W - 1) / 2, (H - 1) / 2)``. Flat pixel
  indices are ``v * W + u`` (row-major, as ``depth.ravel()``).
* Depth images hold the distance along the optical axis (the camera-frame z), in metres; 0 marks
  pixels without a measurement.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from graspnet2.exceptions import Graspnet2Error
from graspnet2.validation import checked, frozen_config

_EPS = 1e-9

#: RealSense-like default (SR300 / D4xx colour at 640 x 480): fx = fy = 615 px, fov_y ~ 42.6 deg.
DEFAULT_FOCAL_PX = 615.0


class CameraError(Graspnet2Error, ValueError):
    """Camera intrinsics, poses or images are malformed (non-positive, non-finite, wrong shape)."""


@frozen_config(CameraError, prefix="camera ", coerce=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted camera (pixels).

    Attributes:
        width: image width W, pixels.
        height: image height H, pixels.
        fx: focal length along x (columns), pixels.
        fy: focal length along y (rows), pixels.
        cx: principal point column (pixel-centre convention, see module docstring).
        cy: principal point row.
    """

    width: int = checked(640, ge=1)
    height: int = checked(480, ge=1)
    fx: float = checked(DEFAULT_FOCAL_PX, gt=0, unit="px")
    fy: float = checked(DEFAULT_FOCAL_PX, gt=0, unit="px")
    cx: float = checked(319.5)
    cy: float = checked(239.5)

    @classmethod
    def from_fov(
        cls, width: int = 640, height: int = 480, fov_y_deg: float = 42.5
    ) -> CameraIntrinsics:
        """Square pixels, centred principal point and the given vertical field of view.

        Args:
            width: image width, pixels.
            height: image height, pixels.
            fov_y_deg: full vertical field of view, degrees, in (0, 180).

        Raises:
            CameraError: non-positive size or a field of view outside (0, 180) degrees.
        """
        fov = float(fov_y_deg)
        if not (math.isfinite(fov) and 0.0 < fov < 180.0):
            raise CameraError(f"fov_y_deg must be in (0, 180) degrees, got {fov_y_deg!r}")
        if isinstance(height, bool) or not float(height) > 0:
            raise CameraError(f"camera height must be a positive integer, got {height!r}")
        f = 0.5 * float(height) / math.tan(math.radians(fov) / 2.0)
        return cls(
            width=width,
            height=height,
            fx=f,
            fy=f,
            cx=(float(width) - 1.0) / 2.0,
            cy=(float(height) - 1.0) / 2.0,
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W), the shape of an image from this camera."""
        return (self.height, self.width)

    @property
    def fov_y_deg(self) -> float:
        """Vertical field of view through the image centre, degrees."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the usual name of the matrix)
        """(3, 3) camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def pixel_rays_cam(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Ray through the centre of every pixel, scaled so that its z component is 1.

    Returns:
        (H * W, 3) float64 directions in the camera frame, row-major (index v * W + u); a point at
        depth z on pixel i is ``z * rays[i]``.
    """
    u = (np.arange(intrinsics.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    rays = np.empty((intrinsics.height, intrinsics.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays.reshape(-1, 3)


def deproject(depth_m: np.ndarray, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Back-project the valid pixels of a depth image into camera-frame points.

    Args:
        depth_m: (H, W) depth along the optical axis, metres; pixels that are not finite or not
            > 0 have no measurement and are skipped.
        intrinsics: the camera that took the image.

    Returns:
        points_cam: (N, 3) float64 camera-frame points, metres.
        pixel_index: (N,) int64 flat pixel indices ``v * W + u`` of the points, ascending.

    Raises:
        CameraError: the depth image does not have shape (H, W).
    """
    depth = np.asarray(depth_m)
    if depth.shape != intrinsics.shape:
        raise CameraError(f"depth image has shape {depth.shape}, camera expects {intrinsics.shape}")
    flat = depth.reshape(-1)
    with np.errstate(invalid="ignore"):
        pixel_index = np.flatnonzero(np.isfinite(flat) & (flat > 0))
    z = flat[pixel_index].astype(np.float64)
    u = (pixel_index % intrinsics.width).astype(np.float64)
    v = (pixel_index // intrinsics.width).astype(np.float64)
    points = np.empty((len(pixel_index), 3))
    points[:, 0] = (u - intrinsics.cx) * z / intrinsics.fx
    points[:, 1] = (v - intrinsics.cy) * z / intrinsics.fy
    points[:, 2] = z
    return points, pixel_index.astype(np.int64)


def project(points_cam: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Project camera-frame points into pixel coordinates.

    Args:
        points_cam: (N, 3) camera-frame points, metres.
        intrinsics: the camera.

    Returns:
        (N, 2) float64 pixel coordinates (u, v) (pixel-centre convention); NaN for points with
        z <= 0 (behind or on the camera plane). Points outside the image are not clipped.

    Raises:
        CameraError: ``points_cam`` is not (N, 3).
    """
    p = np.asarray(points_cam, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise CameraError(f"points_cam must have shape (N, 3), got {p.shape}")
    z = p[:, 2]
    front = z > 0
    uv = np.full((len(p), 2), np.nan)
    uv[front, 0] = intrinsics.fx * p[front, 0] / z[front] + intrinsics.cx
    uv[front, 1] = intrinsics.fy * p[front, 1] / z[front] + intrinsics.cy
    return uv


def look_at(
    eye_world: np.ndarray,
    target_world: np.ndarray,
    up_world: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> np.ndarray:
    """Pose of a camera at ``eye_world`` whose optical axis passes through ``target_world``.

    OpenCV camera frame: z from the eye towards the target, x = z x up (image right), y = z x x
    (image down), so ``up_world`` points towards the top of the image. When the view direction is
    (anti)parallel to ``up_world`` (e.g. looking straight down with up = +z), up is replaced by
    world +y (or +x if that is parallel too), so the image top faces world +y.

    Args:
        eye_world: (3,) camera centre, metres.
        target_world: (3,) a point on the optical axis, metres.
        up_world: (3,) the direction that should appear up in the image (any length).

    Returns:
        (4, 4) T_world_cam, a proper rigid transform.

    Raises:
        CameraError: non-finite input, eye equal to target, or a zero up vector.
    """
    eye = _vec3("eye_world", eye_world)
    target = _vec3("target_world", target_world)
    up = _vec3("up_world", up_world)
    forward = target - eye
    dist = np.linalg.norm(forward)
    if dist < _EPS:
        raise CameraError("look_at: eye and target coincide, the view direction is undefined")
    if np.linalg.norm(up) < _EPS:
        raise CameraError("look_at: up_world has zero length")
    z = forward / dist
    x = np.cross(z, up / np.linalg.norm(up))
    if np.linalg.norm(x) < 1e-6:
        for fallback in ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)):
            x = np.cross(z, np.array(fallback))
            if np.linalg.norm(x) >= 1e-6:
                break
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def camera_pose_on_sphere(
    target_world: np.ndarray | tuple[float, float, float],
    distance_m: float,
    elevation_deg: float,
    azimuth_deg: float,
) -> np.ndarray:
    """Camera looking at ``target_world`` from a point on a sphere around it.

    The eye is at ``target + distance * (cos(el) cos(az), cos(el) sin(az), sin(el))`` (world z up,
    azimuth from world +x towards +y). The image top faces away from the camera's side of the
    target (world up projected into the image); at elevation 90 the limit of that direction,
    ``-(cos az, sin az, 0)``, is used, so poses vary continuously up to the zenith.

    Args:
        target_world: (3,) the point the optical axis passes through, metres.
        distance_m: eye-target distance, metres (> 0).
        elevation_deg: angle above the target's horizontal plane, degrees, in [-90, 90].
        azimuth_deg: degrees.

    Returns:
        (4, 4) T_world_cam.

    Raises:
        CameraError: non-positive distance or an elevation outside [-90, 90].
    """
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise CameraError(f"camera distance must be > 0 m, got {distance_m}")
    if not -90.0 <= elevation_deg <= 90.0:
        raise CameraError(f"elevation must be in [-90, 90] degrees, got {elevation_deg}")
    target = _vec3("target_world", target_world)
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([0.0, 0.0, 1.0])
    if abs(elevation_deg) > 90.0 - 1e-4:
        up = -math.copysign(1.0, elevation_deg) * np.array([math.cos(az), math.sin(az), 0.0])
    return look_at(target + distance_m * direction, target, up)


def sample_camera_pose(
    rng: np.random.Generator,
    target_world: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    distance_range_m: tuple[float, float] = (0.5, 0.8),
    elevation_range_deg: tuple[float, float] = (40.0, 90.0),
    azimuth_range_deg: tuple[float, float] = (0.0, 360.0),
) -> np.ndarray:
    """A random camera whose optical axis passes through ``target_world`` (paper IV.B, step 16).

    The distance and azimuth are uniform in their ranges; the view direction is uniform over the
    area of the spherical zone between the two elevations (sin(elevation) is uniform), so high
    elevations are not over-represented. See :func:`camera_pose_on_sphere` for the frame.

    Args:
        rng: the random generator.
        target_world: (3,) e.g. the tote centre o_w, metres.
        distance_range_m: (min, max) eye-target distance, metres, min > 0.
        elevation_range_deg: (min, max) elevation above the horizontal, degrees, in [-90, 90].
        azimuth_range_deg: (min, max) azimuth, degrees.

    Returns:
        (4, 4) T_world_cam.

    Raises:
        CameraError: a range is reversed, non-finite or out of bounds.
    """
    d0, d1 = _range("distance_range_m", distance_range_m)
    e0, e1 = _range("elevation_range_deg", elevation_range_deg)
    a0, a1 = _range("azimuth_range_deg", azimuth_range_deg)
    if d0 <= 0:
        raise CameraError(f"distance_range_m must be > 0, got {distance_range_m}")
    if e0 < -90.0 or e1 > 90.0:
        raise CameraError(f"elevation_range_deg must lie in [-90, 90], got {elevation_range_deg}")
    distance = rng.uniform(d0, d1)
    s = rng.uniform(math.sin(math.radians(e0)), math.sin(math.radians(e1)))
    elevation = math.degrees(math.asin(min(1.0, max(-1.0, s))))
    azimuth = rng.uniform(a0, a1)
    return camera_pose_on_sphere(target_world, distance, elevation, azimuth)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (N, 3) points: ``points_a = R points_b + t`` (float64)."""
    T = np.asarray(T_a_b, dtype=np.float64)
    p = np.asarray(points_b, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def _vec3(name: str, v: ArrayLike) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,):
        raise CameraError(f"{name} must be a 3-vector, got shape {np.shape(v)}")
    if not np.all(np.isfinite(a)):
        raise CameraError(f"{name} must be finite, got {a}")
    return a


def _range(name: str, r: Iterable[float]) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in r)
    except (TypeError, ValueError) as err:
        raise CameraError(f"{name} must be a (min, max) pair, got {r!r}") from err
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise CameraError(f"{name} must be a finite (min, max) pair with min <= max, got {r!r}")
    return lo, hi
