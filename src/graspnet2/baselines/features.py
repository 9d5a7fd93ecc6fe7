"""Classifier inputs of the sampling baselines, computed per grasp candidate.

* PointNetGPD (:func:`pointnetgpd_features`): the cloud points inside the closing region (the
  box between the open fingers: |x| <= max opening / 2, |y| <= finger width / 2, z from the
  fingertips back to the palm, grasp frame of ``geometry/gripper.py``), expressed in the
  grasp frame and divided by the region's half extents so that the region maps onto
  [-1, 1]^3 (x by w/2, y by finger width / 2, z + L/2 by L/2). The set is resampled to
  ``num_points`` points (default 512, between PointNetGPD's 500 and 750 and a power of two): a
  random subset without replacement when the region holds more, all of them plus random
  repeats when it holds fewer, zeros when it is empty (``count`` says so). Only the grasp
  frame enters, so rigidly moving the cloud and the grasp together leaves the features
  unchanged.
* GQ-CNN (:func:`gqcnn_features`): a ``crop_px`` x ``crop_px`` (default 32) patch of a
  top-down depth map of the cloud (:func:`render_topdown`: an orthographic virtual camera
  looking down -z, the highest point per ``pixel_m`` cell as a z-buffer, empty cells
  within the cloud's bounds filled from the nearest observed cell, the margin set to the
  ground), centred on the grasp centre and rotated so that the opening axis runs along
  the patch's columns, covering ``crop_m`` (default 96 mm: the open gripper and its
  surroundings), sampled bilinearly. Values are depths relative to the grasp
  point p (positive below it), divided by ``depth_scale_m``; the second input is the gripper
  depth, the fingertips' depth below p (eq. 4's d), divided by the same scale. Dex-Net's
  absolute depths with dataset mean subtraction become per-grasp relative depths here, which
  makes the input invariant to the camera height and the tote's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import distance_transform_edt, map_coordinates

from graspnet2.baselines.errors import BaselineError
from graspnet2.geometry.approach import CloudIndex
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.validation import checked, frozen_config, spec


# ---------------------------------------------------------------------------- depth map
@frozen_config(BaselineError, prefix="TopDownConfig.")
class TopDownConfig:
    """The virtual top-down camera (orthographic, scene frame, metres).

    Attributes:
        pixel_m: side of one pixel.
        margin_m: the map extends this far beyond the cloud's xy bounds.
        ground_z_m: height of the ground plane (scene frame: 0). Empty cells inside the
            cloud's xy bounds (sparsity, occlusion shadows) take the height of the nearest
            observed cell, as Dex-Net inpaints its depth images; cells outside them (the
            margin) take the ground height, so that no object is extended past the cloud.
        max_pixels: most pixels along a side (a larger cloud is an error: not a tote scene).
    """

    pixel_m: float = checked(0.002, gt=0, le=0.05, unit="m")
    margin_m: float = checked(0.06, ge=0, le=0.5, unit="m")
    ground_z_m: float = checked(0.0)
    max_pixels: int = checked(1024, ge=8)


@dataclass(frozen=True, eq=False)
class TopDownImage:
    """A height map of a cloud seen from above.

    Pixel (row i, column j) has its centre at scene ``(x0 + j * pixel_m, y0 + i * pixel_m)``;
    cells are anchored at multiples of ``pixel_m`` so that shifting a cloud by whole pixels,
    or turning it by 90 degrees about z, moves the map without resampling it.

    Attributes:
        height_m: (H, W) highest z in each cell, metres (holes filled as
            :class:`TopDownConfig` says).
        observed: (H, W) whether a point fell in the cell.
        origin_xy: (2,) (x0, y0), metres.
        pixel_m: cell side, metres.
    """

    height_m: np.ndarray
    observed: np.ndarray
    origin_xy: np.ndarray
    pixel_m: float

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the height map, in pixels."""
        return self.height_m.shape

    def pixel_xy(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(P, 2) scene xy of pixel centres."""
        return np.stack(
            [self.origin_xy[0] + cols * self.pixel_m, self.origin_xy[1] + rows * self.pixel_m],
            axis=1,
        )

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(P, 2) fractional (row, column) of scene xy points."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack(
            [
                (xy[:, 1] - self.origin_xy[1]) / self.pixel_m,
                (xy[:, 0] - self.origin_xy[0]) / self.pixel_m,
            ],
            axis=1,
        )

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(P,) whether scene xy points lie on the map."""
        rc = self.to_pixels(xy)
        H, W = self.shape
        return (rc[:, 0] >= 0) & (rc[:, 0] <= H - 1) & (rc[:, 1] >= 0) & (rc[:, 1] <= W - 1)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(P,) bilinear height at scene xy points (the border value outside), metres."""
        rc = self.to_pixels(xy)
        return map_coordinates(self.height_m, rc.T, order=1, mode="nearest")


def render_topdown(points_scene: np.ndarray, config: TopDownConfig) -> TopDownImage:
    """The height map of a cloud (module docstring): z-buffer of the highest point per cell.

    Args:
        points_scene: (M, 3) cloud, scene frame (z up), metres; M >= 1.
        config: pixel size and margin.

    Raises:
        BaselineError: an empty cloud, or one too large for ``max_pixels``.
    """
    pts = np.asarray(points_scene, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise BaselineError(f"render_topdown needs an (M >= 1, 3) cloud, got {pts.shape}")
    px = float(config.pixel_m)
    cell = np.floor(pts[:, :2] / px).astype(np.int64)  # cell (a, b) has centre ((a + .5) px, ...)
    m = int(math.ceil(config.margin_m / px))
    lo = cell.min(axis=0) - m
    hi = cell.max(axis=0) + m
    W, H = (hi - lo + 1).tolist()
    if max(W, H) > config.max_pixels:
        raise BaselineError(
            f"the cloud spans {W} x {H} pixels of {px} m (> max_pixels={config.max_pixels}): "
            "crop it to the workspace, or raise TopDownConfig.pixel_m"
        )
    flat = (cell[:, 1] - lo[1]) * W + (cell[:, 0] - lo[0])
    height = np.full(H * W, -np.inf)
    np.maximum.at(height, flat, pts[:, 2])
    height = height.reshape(H, W)
    observed = np.isfinite(height)
    if not observed.any():
        height = np.full((H, W), config.ground_z_m)
    elif not observed.all():
        _, (ri, ci) = distance_transform_edt(~observed, return_indices=True)
        height = height[ri, ci]
        inside = np.zeros((H, W), dtype=bool)
        inside[m : H - m, m : W - m] = True
        height[~inside] = config.ground_z_m
    origin = (lo + 0.5) * px
    return TopDownImage(height, observed, origin.astype(np.float64), px)


# --------------------------------------------------------------------------- PointNetGPD
@frozen_config(BaselineError, prefix="PointCloudFeatureConfig.", coerce=True)
class PointCloudFeatureConfig:
    """PointNetGPD's input (module docstring).

    Attributes:
        num_points: points per candidate after resampling.
        cell_m: ball-grid cell of the closing-region query (speed only).
        context_m: how far the box reaches past the closing region on every side, metres (0:
            PointNetGPD's closing region). The analytic check rejects two thirds of the
            network's first grasps for collisions of the fingers or the palm, which lie outside
            the closing region: a few centimetres let a classifier see what they would hit.
    """

    num_points: int = checked(512, ge=1)
    cell_m: float = checked(0.02, gt=0, unit="m")
    context_m: float = checked(0.0, ge=0, le=0.1, unit="m")


@dataclass(frozen=True, eq=False)
class PointCloudFeatures:
    """Attributes: points (K, P, 3) float32 normalised closing-region points; count (K,) how
    many distinct cloud points the region held.
    """

    points: np.ndarray
    count: np.ndarray


def closing_half_extents(gripper: GripperSpec) -> np.ndarray:
    """(3,) half sides of the closing region: (w/2, finger width / 2, L/2), metres."""
    return np.array(
        [0.5 * gripper.max_opening_m, 0.5 * gripper.finger_width_m, 0.5 * gripper.finger_length_m]
    )


def pointnetgpd_features(
    index: CloudIndex,
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
    config: PointCloudFeatureConfig,
    rng: np.random.Generator,
) -> PointCloudFeatures:
    """Closing-region points of each grasp (grown by ``config.context_m``), grasp frame,
    normalised to the box and resampled.

    Args:
        index: the observed cloud.
        T_scene_grasp: (K, 4, 4) grasp poses (origin at the fingertips).
        gripper: the gripper (its open fingers bound the region).
        config: the resampled count.
        rng: draws the subsets and repeats.

    Returns:
        The features; the points of a grasp depend only on the cloud in its grasp frame.
    """
    T = np.asarray(T_scene_grasp, dtype=np.float64).reshape(-1, 4, 4)
    K, P = len(T), config.num_points
    half = closing_half_extents(gripper) + config.context_m
    centre = np.array([0.0, 0.0, -closing_half_extents(gripper)[2]])
    out = np.zeros((K, P, 3), dtype=np.float32)
    if K == 0:
        return PointCloudFeatures(out, np.zeros(0, np.int64))
    hits = index.points_in_box(T, centre - half, centre + half, cell_m=config.cell_m)
    # dedupe (frame, point) pairs and order them canonically: by frame, then cloud row
    M = max(len(index), 1)
    key, first = np.unique(hits.frame * M + hits.point, return_index=True)
    frame = key // M
    local = hits.local[first]
    count = np.bincount(frame, minlength=K)
    if len(key) == 0:
        return PointCloudFeatures(out, count)
    # a random order within each frame: sort by (frame, random key)
    order = np.lexsort((rng.random(len(key)), frame))
    local = local[order]
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    j = np.arange(P)[None, :]
    c = count[:, None]
    repeat = np.floor(rng.random((K, P)) * np.maximum(c, 1)).astype(np.int64)
    pick = np.where(j < c, j, repeat)
    rows = np.flatnonzero(count > 0)
    sel = start[rows, None] + pick[rows]
    out[rows] = ((local[sel] - centre) / half).astype(np.float32)
    return PointCloudFeatures(out, count)


# -------------------------------------------------------------------------------- GQ-CNN
@frozen_config(BaselineError, prefix="DepthCropConfig.", coerce=True)
class DepthCropConfig:
    """GQ-CNN's input (module docstring).

    Attributes:
        crop_px: side of the square patch, pixels.
        crop_m: side of the patch in the scene, metres.
        depth_scale_m: depths are divided by this.
        topdown: the depth map the patch is cut from.
    """

    crop_px: int = checked(32, ge=4)
    crop_m: float = checked(0.096, gt=0, le=0.5, unit="m")
    depth_scale_m: float = checked(0.05, gt=0, le=0.5, unit="m")
    topdown: TopDownConfig = field(default_factory=TopDownConfig, metadata=spec())


@dataclass(frozen=True, eq=False)
class DepthCropFeatures:
    """Attributes: image (K, 1, S, S) float32 relative depth crops; gripper_depth (K, 1)
    float32 scaled fingertip depth below p.
    """

    image: np.ndarray
    gripper_depth: np.ndarray


def grasp_axis_angle(opening: np.ndarray) -> np.ndarray:
    """(K,) angle of the opening's xy projection, radians (the crop's column axis)."""
    r = np.asarray(opening, dtype=np.float64).reshape(-1, 3)
    return np.arctan2(r[:, 1], r[:, 0])


def gqcnn_features(
    image: TopDownImage, grasps: GraspBatch, config: DepthCropConfig
) -> DepthCropFeatures:
    """Axis-aligned depth crops around each grasp (module docstring).

    Args:
        image: the depth map of the cloud.
        grasps: K grasps (scene frame); their p gives the centre and the reference depth,
            the xy projection of r the crop's orientation, d the gripper depth.
        config: crop size and scaling.
    """
    K, S = len(grasps), config.crop_px
    step = config.crop_m / S
    offs = (np.arange(S) - 0.5 * (S - 1)) * step
    u, v = np.meshgrid(offs, offs)  # u along the opening (columns), v across (rows)
    phi = grasp_axis_angle(grasps.opening)
    c, s = np.cos(phi)[:, None, None], np.sin(phi)[:, None, None]
    x = grasps.points[:, 0, None, None] + c * u - s * v
    y = grasps.points[:, 1, None, None] + s * u + c * v
    height = image.height_at(np.stack([x.reshape(-1), y.reshape(-1)], axis=1)).reshape(K, S, S)
    rel = (grasps.points[:, 2, None, None] - height) / config.depth_scale_m
    gd = (grasps.depth / config.depth_scale_m)[:, None]
    return DepthCropFeatures(rel[:, None].astype(np.float32), gd.astype(np.float32))
