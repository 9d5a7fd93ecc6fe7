"""Fingertips over space the camera never saw.

Eq. 4 reads an empty finger footprint as free space down to d_max. From one view that is
right only where the camera saw what lies below: the ground, or an object, under the
fingertip. Where it saw nothing at all under a fingertip (an object's own shadow, a
neighbour's, or past the crop), the space is unknown, not free: in clutter removal with the
release model most misses had a finger at d = d_max stopped about 40 mm above its tips, on
something the view did not show (docs/model_card.md). :func:`unseen_below` flags the grasps
with a fingertip over such a column, so the predictor can try them after the others
(``PredictorConfig.demote_unseen_below``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference.workspace import GroundPlane


def unseen_below(
    cloud_points: np.ndarray,
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
    ground: GroundPlane | None,
    radius_m: float,
    tolerance_m: float = 0.003,
) -> np.ndarray:
    """(K,) whether some fingertip of the open gripper has no observed point below it.

    Args:
        cloud_points: (M, 3) the observed cloud, scene frame (z up), metres.
        T_scene_grasp: (K, 4, 4) grasp poses (origin at the fingertips' plane).
        gripper: its open fingers' tips are at x = +-(max_opening + thickness) / 2.
        ground: heights are measured above it (None: above z = 0).
        radius_m: a point counts as below a tip within this distance in the xy plane.
        tolerance_m: and at most this much above the tip.
    """
    K = len(T_scene_grasp)
    if K == 0:
        return np.zeros(0, dtype=bool)
    if not len(cloud_points):
        return np.ones(K, dtype=bool)
    x_tip = 0.5 * (gripper.max_opening_m + gripper.finger_thickness_m)
    T = np.asarray(T_scene_grasp, dtype=np.float64)
    tips = np.concatenate([T[:, :3, 3] + s * x_tip * T[:, :3, 0] for s in (1.0, -1.0)])
    heights = _height(cloud_points, ground)
    tip_heights = _height(tips, ground)
    near = cKDTree(cloud_points[:, :2]).query_ball_point(tips[:, :2], radius_m)
    seen = np.array(
        [
            bool(len(rows)) and bool((heights[rows] <= h + tolerance_m).any())
            for rows, h in zip(near, tip_heights, strict=True)
        ]
    )
    return ~(seen[:K] & seen[K:])


def _height(points: np.ndarray, ground: GroundPlane | None) -> np.ndarray:
    return points[:, 2] if ground is None else ground.height(points)
