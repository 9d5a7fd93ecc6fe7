"""Geometry value objects: gripper specs, grasp frames (numpy/scipy only)."""

from graspnet2.geometry.grasp import (
    GraspBatch,
    canonical_opening,
    opening_angle_rad,
    orthogonalize_opening,
)
from graspnet2.geometry.gripper import Box, GripperSpec

__all__ = [
    "Box",
    "GraspBatch",
    "GripperSpec",
    "canonical_opening",
    "opening_angle_rad",
    "orthogonalize_opening",
]
