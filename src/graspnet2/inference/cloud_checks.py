"""Checks of a scene-frame cloud before the network sees it: shape, dtype, NaN, units, frame.

Each refusal is a :class:`CloudError` that says what to fix (docs/reliability.md, rows 9-11).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from graspnet2.inference.errors import CloudError
from graspnet2.inference.predictor_config import PredictorConfig

#: Points the unit / frame checks of check_scene_cloud look at (an even stride of the cloud).
_CHECK_SAMPLE = 20000


def check_scene_cloud(points: Any, config: PredictorConfig | None = None) -> np.ndarray:
    """Validate a scene-frame cloud and return it as (N, 3) float64.

    Raises:
        CloudError: wrong shape or dtype, empty, NaN/inf, millimetres, or not in the scene
            frame; the message says what to fix.
    """
    config = config or PredictorConfig()
    arr = _point_array(points)
    pts = _finite_points(arr, config)
    # the unit and frame heuristics look at an evenly strided sample (fast on 300k points)
    sample = pts[:: max(1, len(pts) // _CHECK_SAMPLE)]
    _check_extent_and_units(pts, sample, config)
    _check_scene_frame(sample, config)
    return pts


def _point_array(points: Any) -> np.ndarray:
    """``points`` as a non-empty (N, 3) float array (a torch tensor is copied to numpy)."""
    if hasattr(points, "detach"):  # a torch tensor
        points = points.detach().cpu().numpy()
    arr = np.asarray(points)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise CloudError(f"the cloud must be a float array of metres, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CloudError(f"the cloud must have shape (N, 3) (x, y, z in metres), got {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer):
        raise CloudError(
            f"the cloud has integer dtype {arr.dtype}: integer coordinates are usually "
            "millimetres or raw sensor units; pass float metres"
        )
    if arr.shape[0] == 0:
        raise CloudError("the cloud is empty (N = 0): nothing to predict grasps on")
    return arr


def _finite_points(arr: np.ndarray, config: PredictorConfig) -> np.ndarray:
    """``arr`` as float64, refused with NaN/inf points or fewer than ``min_points``."""
    pts = np.asarray(arr, dtype=np.float64)
    if not np.isfinite(pts).all():
        bad = int((~np.all(np.isfinite(pts), axis=1)).sum())
        raise CloudError(
            f"{bad} of {len(pts)} points have NaN or infinite coordinates: "
            "drop them first (e.g. points[np.isfinite(points).all(axis=1)])"
        )
    if len(pts) < config.min_points:
        raise CloudError(
            f"the cloud has {len(pts)} point{'' if len(pts) == 1 else 's'}, fewer than "
            f"min_points = {config.min_points}: "
            "too few to show a ground and an object on it (a depth image of a table gives "
            "tens of thousands); pass the whole observed cloud"
        )
    return pts


def _check_extent_and_units(pts: np.ndarray, sample: np.ndarray, config: PredictorConfig) -> None:
    """Refuse a cloud smaller than a grasp's footprint, or one that looks like millimetres."""
    extent = float(np.max(sample.max(axis=0) - sample.min(axis=0)))
    extent_xy = float(np.max(pts[:, :2].max(axis=0) - pts[:, :2].min(axis=0)))
    if extent_xy < config.min_extent_m:
        raise CloudError(
            f"the cloud spans {extent_xy:.4f} m in x and y, less than min_extent_m = "
            f"{config.min_extent_m} m: smaller than a grasp's footprint, it cannot show an "
            "object on a ground"
        )
    median_abs_z = float(np.median(np.abs(sample[:, 2])))
    if extent > config.max_extent_m or median_abs_z > config.max_median_abs_z_m:
        raise CloudError(
            f"the cloud spans {extent:.3g} and its median |z| is {median_abs_z:.3g}: this looks "
            "like millimetres; pass metres (divide by 1000)"
        )


def _check_scene_frame(sample: np.ndarray, config: PredictorConfig) -> None:
    """Refuse a cloud whose median height or centroid says it is not in the scene frame."""
    median_z = float(np.median(sample[:, 2]))
    if config.max_median_height_m is not None and median_z > config.max_median_height_m:
        raise CloudError(
            f"the cloud's median height is {median_z:.3f} m above z = 0: it does not look like "
            "a scene-frame cloud (ground plane z = 0 under the workspace, z up); transform it "
            "first, e.g. with graspnet2.inference.cloud_from_depth for a depth image"
        )
    centroid = sample.mean(axis=0)
    distance = float(np.linalg.norm(centroid))
    if distance > config.workspace_radius_m:
        raise CloudError(
            f"the cloud's centroid {np.round(centroid, 3).tolist()} m is {distance:.2f} m from "
            f"the scene origin (more than workspace_radius_m = {config.workspace_radius_m} m): "
            "put the scene origin on the ground plane under the workspace, z up (as "
            "cloud_from_depth does), or raise workspace_radius_m"
        )
