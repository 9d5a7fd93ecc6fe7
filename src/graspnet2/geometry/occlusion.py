"""What the camera did not see: how far behind the observed surface the open gripper reaches.

A depth camera sees the first surface along each pixel's ray; everything farther along that
ray is unknown (the rest of an object, or free space in its shadow). A collision test against
the observed cloud calls all of it free, so a grasp whose finger descends behind an object's
visible side may close into the object's unseen part. :func:`observed_depth_image` rebuilds
the camera's depth image from the observed cloud (the nearest point per pixel), and
:func:`behind_surface_m` samples each box of the open gripper on a grid and returns, per box,
how far its deepest sample lies behind the surface seen at its pixel (negative: every sample
in front, i.e. in space the camera saw to be free).

The depth image is only as complete as the cloud: a pixel none of its points falls in (off
the cloud, or a point the caller cropped away, e.g. outside the tote) holds +inf, so a sample
there counts as seen free. With a cropped cloud the unseen share is a lower bound.
"""

from __future__ import annotations

import numpy as np

from graspnet2.geometry.camera import CameraIntrinsics, project, transform_points
from graspnet2.geometry.gripper import GripperSpec

#: samples per box along (x, y, z) of the grasp frame, as cell centres (never on a face): the
#: fingers are 8 x 20 x 45 mm in the paper gripper, so about 4 x 7 x 8 mm per cell
SAMPLES_PER_BOX = (2, 3, 6)


def observed_depth_image(
    points_scene: np.ndarray, T_scene_cam: np.ndarray, intrinsics: CameraIntrinsics
) -> np.ndarray:
    """(H, W) float64 depth (metres along the optical axis) of the nearest observed point in
    each pixel; +inf where no point falls (no point of the cloud there: read as free).
    """
    pts_cam = transform_points(np.linalg.inv(np.asarray(T_scene_cam, float)), points_scene)
    uv = project(pts_cam, intrinsics)
    ok = np.isfinite(uv).all(axis=1)
    # pixel i's centre is at u = i (``camera.deproject``)
    u = np.round(uv[ok, 0]).astype(np.int64)
    v = np.round(uv[ok, 1]).astype(np.int64)
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    depth = np.full(intrinsics.width * intrinsics.height, np.inf)
    np.minimum.at(depth, v[inside] * intrinsics.width + u[inside], pts_cam[ok, 2][inside])
    return depth.reshape(intrinsics.height, intrinsics.width)


def box_samples_grasp(gripper: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """Grid samples of the open gripper's boxes in the grasp frame: (S, 3) points and (S,) the
    index of each one's box (``GripperSpec.boxes`` order: fingers, then palm).
    """
    points, owner = [], []
    for b, box in enumerate(gripper.boxes()):
        lo, hi = box.bounds_grasp()
        axes = [
            lo[i] + (hi[i] - lo[i]) * (np.arange(n) + 0.5) / n
            for i, n in enumerate(SAMPLES_PER_BOX)
        ]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        points.append(grid)
        owner.append(np.full(len(grid), b))
    return np.concatenate(points), np.concatenate(owner)


def behind_surface_m(
    depth_m: np.ndarray,
    T_scene_cam: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
) -> np.ndarray:
    """(K, B) how far (metres) the deepest grid sample of each of the gripper's B boxes lies
    behind the observed surface at its pixel; -inf for a box with no sample over the cloud.

    Args:
        depth_m: (H, W) from :func:`observed_depth_image`.
        T_scene_cam: (4, 4) the camera's pose in the scene frame (optical axis +z).
        intrinsics: the camera.
        T_scene_grasp: (K, 4, 4) open-gripper poses.
        gripper: the gripper (fully open).
    """
    samples, owner = box_samples_grasp(gripper)
    T = np.asarray(T_scene_grasp, dtype=np.float64).reshape(-1, 4, 4)
    T_cam_grasp = np.linalg.inv(np.asarray(T_scene_cam, float))[None] @ T
    pts = np.einsum("kij,sj->ksi", T_cam_grasp[:, :3, :3], samples) + T_cam_grasp[:, None, :3, 3]
    uv = project(pts.reshape(-1, 3), intrinsics)
    ok = np.isfinite(uv).all(axis=1)
    u = np.where(ok, np.round(np.nan_to_num(uv[:, 0])), -1).astype(np.int64)
    v = np.where(ok, np.round(np.nan_to_num(uv[:, 1])), -1).astype(np.int64)
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    surface = np.full(len(u), np.inf)
    surface[inside] = depth_m[v[inside], u[inside]]
    gap = pts.reshape(-1, 3)[:, 2] - surface  # -inf off the cloud
    gap = gap.reshape(len(T), len(samples))
    n_boxes = int(owner.max()) + 1
    return np.stack([gap[:, owner == b].max(axis=1) for b in range(n_boxes)], axis=1)
