"""Grasp selection: non-maximum suppression of near-duplicate grasps (numpy/scipy)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.grasp import opening_angle_rad
from graspnet2.inference.errors import InferenceConfigError


def _angle_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / np.maximum(
        np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12
    )
    return np.arccos(np.clip(cos, -1.0, 1.0))


def duplicate_pairs(
    points: np.ndarray,
    approach: np.ndarray,
    opening: np.ndarray,
    distance_m: float,
    angle_rad: float,
) -> np.ndarray:
    """Pairs (i, j), i < j, of grasps that are near-duplicates of each other.

    Two grasps are duplicates when their points are closer than ``distance_m``, their
    approach vectors differ by less than ``angle_rad`` and their opening vectors, taken modulo
    the gripper symmetry (r and -r are one grasp), differ by less than ``angle_rad``.

    Returns:
        (P, 2) int64.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = cKDTree(p).query_pairs(distance_m, output_type="ndarray").astype(np.int64)
    if not len(pairs):
        return pairs.reshape(0, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    n = np.asarray(approach, dtype=np.float64)
    r = np.asarray(opening, dtype=np.float64)
    same = (_angle_rad(n[i], n[j]) < angle_rad) & (opening_angle_rad(r[i], r[j]) < angle_rad)
    return np.sort(pairs[same], axis=1)


def non_maximum_suppression(
    points: np.ndarray,
    approach: np.ndarray,
    opening: np.ndarray,
    priority: np.ndarray,
    distance_m: float = 0.01,
    angle_deg: float = 30.0,
) -> np.ndarray:
    """Greedy NMS: keep the highest-priority grasp, drop its duplicates, repeat.

    Args:
        points: (K, 3) grasp points p, metres.
        approach: (K, 3) approach vectors n.
        opening: (K, 3) opening vectors r.
        priority: (K,) e.g. the predicted score; higher is kept first (ties: lower index).
        distance_m: duplicates are closer than this (metres).
        angle_deg: and differ by less than this in approach and in opening (degrees).

    Returns:
        (K',) int64 indices of the kept grasps, in decreasing priority.

    Raises:
        InferenceConfigError: for a negative distance or an angle outside [0, 180].
    """
    if not (math.isfinite(distance_m) and distance_m >= 0):
        raise InferenceConfigError(f"NMS distance must be >= 0 m, got {distance_m}")
    if not (math.isfinite(angle_deg) and 0 <= angle_deg <= 180):
        raise InferenceConfigError(f"NMS angle must be in [0, 180] degrees, got {angle_deg}")
    order = np.argsort(-np.asarray(priority, dtype=np.float64), kind="stable")
    K = len(order)
    if K == 0 or distance_m == 0 or angle_deg == 0:
        return order.astype(np.int64)
    pts = np.asarray(points)[order]
    pairs = duplicate_pairs(
        pts,
        np.asarray(approach)[order],
        np.asarray(opening)[order],
        distance_m,
        math.radians(angle_deg),
    )
    # CSR lists of the worse duplicates of each grasp (in priority order, i < j)
    pairs = pairs[np.argsort(pairs[:, 0], kind="stable")]
    starts = np.searchsorted(pairs[:, 0], np.arange(K + 1))
    worse = pairs[:, 1]
    removed = np.zeros(K, dtype=bool)
    kept = []
    for i in range(K):
        if removed[i]:
            continue
        kept.append(i)
        removed[worse[starts[i] : starts[i + 1]]] = True
    return order[np.asarray(kept, dtype=np.int64)]
