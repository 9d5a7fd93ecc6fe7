"""Grasp prediction: GraspPredictor (points in, grasps out), eq. 4, selection, depth input."""

from graspnet2.geometry.approach import (
    ApproachConfig,
    CloudIndex,
    approach_distance,
    collides,
    deepest_approach,
    grasp_frames,
    opening_width,
)
from graspnet2.geometry.grasp_set import FRANKA_HAND_TO_TCP_M, Grasp, GraspSet
from graspnet2.inference.cloud_checks import check_scene_cloud
from graspnet2.inference.depth_input import DepthInputConfig, SceneCloud, cloud_from_depth
from graspnet2.inference.errors import (
    CheckpointError,
    CloudError,
    DepthInputError,
    GraspSetError,
    InferenceConfigError,
    InferenceError,
    InputFileError,
)
from graspnet2.inference.predictor import GraspPredictor, StageTimings
from graspnet2.inference.predictor_config import (
    PAPER_CATEGORY_THRESHOLD,
    PREDICTOR_PRESETS,
    PredictorConfig,
)
from graspnet2.inference.rotation import RotationRefineConfig, refine_openings
from graspnet2.inference.selection import non_maximum_suppression

__all__ = [
    "FRANKA_HAND_TO_TCP_M",
    "PAPER_CATEGORY_THRESHOLD",
    "PREDICTOR_PRESETS",
    "ApproachConfig",
    "CheckpointError",
    "CloudError",
    "CloudIndex",
    "DepthInputConfig",
    "DepthInputError",
    "Grasp",
    "GraspPredictor",
    "GraspSet",
    "GraspSetError",
    "InferenceConfigError",
    "InferenceError",
    "InputFileError",
    "PredictorConfig",
    "RotationRefineConfig",
    "SceneCloud",
    "StageTimings",
    "approach_distance",
    "check_scene_cloud",
    "cloud_from_depth",
    "collides",
    "deepest_approach",
    "grasp_frames",
    "non_maximum_suppression",
    "opening_width",
    "refine_openings",
]
