"""Errors of the inference package: each says what was wrong with the input and how to fix it."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class InferenceError(Graspnet2Error, ValueError):
    """Base class of the errors raised while predicting grasps."""


class CloudError(InferenceError):
    """The input point cloud is unusable: wrong shape or dtype, empty, non-finite, in
    millimetres, or not in the scene frame (ground plane z = 0 under the workspace)."""


class DepthInputError(InferenceError):
    """A depth image cannot be turned into a scene cloud: missing intrinsics, wrong image shape,
    a float image in millimetres, or no ground plane found."""


class CheckpointError(InferenceError):
    """A checkpoint is missing, unreadable, unsafe to load, or does not say how to rebuild the
    network it holds."""


class GraspSetError(InferenceError):
    """A grasp set is malformed, empty where a grasp is needed, or a grasp file is unreadable."""


class InputFileError(InferenceError):
    """An input file (cloud, depth image, intrinsics) is missing, unreadable or of an unknown
    type."""


class InferenceConfigError(InferenceError):
    """A predictor, approach or depth-input setting is out of range."""
