"""Errors of the inference package: each says what was wrong with the input and how to fix it."""

from __future__ import annotations

# The base class and the errors of the grasp types in geometry/ live in the lowest layer
# (graspnet2.exceptions); they are re-exported here so ``except InferenceError`` keeps catching
# every error of grasp prediction.
from graspnet2.exceptions import GraspSetError, InferenceConfigError, InferenceError

__all__ = [
    "CheckpointError",
    "CloudError",
    "DepthInputError",
    "GraspSetError",
    "InferenceConfigError",
    "InferenceError",
    "InputFileError",
]


class CloudError(InferenceError):
    """The input point cloud is unusable: wrong shape or dtype, empty, non-finite, in
    millimetres, or not in the scene frame (ground plane z = 0 under the workspace).
    """


class DepthInputError(InferenceError):
    """A depth image cannot be turned into a scene cloud: missing intrinsics, wrong image shape,
    a float image in millimetres, or no ground plane found.
    """


class CheckpointError(InferenceError):
    """A checkpoint is missing, unreadable, unsafe to load, or does not say how to rebuild the
    network it holds.
    """


class InputFileError(InferenceError):
    """An input file (cloud, depth image, intrinsics) is missing, unreadable or of an unknown
    type.
    """
