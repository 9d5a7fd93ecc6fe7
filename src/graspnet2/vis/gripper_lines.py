"""Gripper outlines as 3-D polylines (pure numpy), for drawing many grasps cheaply."""

from __future__ import annotations

import numpy as np

from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec


def gripper_outline_grasp(
    gripper: GripperSpec, width_m: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Polylines of a gripper in the grasp frame: the U of fingers and palm bar (4, 3), and
    the stem behind the palm (2, 3).

    Args:
        gripper: the gripper; finger length and palm position come from it.
        width_m: distance between the fingers to draw; defaults to the maximum opening.
    """
    w = 0.5 * (gripper.max_opening_m if width_m is None else width_m)
    L = gripper.finger_length_m
    stem = L + gripper.palm_thickness_m
    u_shape = np.array([[w, 0, 0], [w, 0, -L], [-w, 0, -L], [-w, 0, 0]], dtype=np.float64)
    return u_shape, np.array([[0, 0, -L], [0, 0, -stem]], dtype=np.float64)


def grasp_outlines(
    T_frame_grasp: np.ndarray, gripper: GripperSpec, widths_m: np.ndarray | None = None
) -> list[np.ndarray]:
    """Polylines of K grasps in the frame of the poses.

    Args:
        T_frame_grasp: (K, 4, 4) grasp poses.
        gripper: the gripper.
        widths_m: (K,) finger separation per grasp; default the maximum opening.

    Returns:
        2K polylines: the U of each gripper and its stem.
    """
    strips: list[np.ndarray] = []
    for k, T in enumerate(np.asarray(T_frame_grasp)):
        width = None if widths_m is None else float(widths_m[k])
        u_shape, stem = gripper_outline_grasp(gripper, width)
        for line in (u_shape, stem):
            strips.append(line @ T[:3, :3].T + T[:3, 3])
    return strips


def red_to_green(values: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """(K, 3) uint8 colours from red (lo) to green (hi), like the paper's figures."""
    t = np.clip((np.asarray(values, dtype=np.float64) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    return np.stack([255 * (1 - t), 255 * t, np.zeros_like(t)], axis=1).astype(np.uint8)


def score_colours(scores: np.ndarray) -> np.ndarray:
    """Red (0) to green (the 95th percentile of ``scores``): the score labels of real grasps
    use only part of [0, 1] (docs/quality.md), so a fixed 0..1 scale would paint them all red.
    """
    scores = np.asarray(scores, dtype=np.float64)
    hi = float(np.percentile(scores, 95)) if scores.size else 1.0
    return red_to_green(scores, 0.0, max(hi, 1e-9))


def ranked_colours(grasps: GraspSet) -> np.ndarray:
    """(K, 3) uint8 colours of a grasp set by the key it is ordered by (its rank_key, else its
    score: ``GraspSet.ordering_key``), so that the first grasp drawn is the greenest; a set
    ranked by confidence or re-ranked by a classifier, coloured by score, would not show that.
    """
    return score_colours(grasps.ordering_key())
