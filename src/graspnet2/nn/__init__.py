"""The network: PointNet++ ops (fast CPU path + pure-torch reference), modules, backbone, head."""

from graspnet2.nn.backbone import PointNet2Backbone
from graspnet2.nn.config import (
    BackboneSpec,
    FPStageSpec,
    GraspNetConfig,
    HeadSpec,
    SAStageSpec,
)
from graspnet2.nn.errors import NetworkConfigError, NetworkError, OpsError
from graspnet2.nn.heads import GraspHead, GraspNetOutput, project_orthogonal
from graspnet2.nn.modules import FeaturePropagation, SetAbstraction, SharedMLP, fold_batchnorm
from graspnet2.nn.network import GraspNet, count_parameters

__all__ = [
    "BackboneSpec",
    "FPStageSpec",
    "FeaturePropagation",
    "GraspHead",
    "GraspNet",
    "GraspNetConfig",
    "GraspNetOutput",
    "HeadSpec",
    "NetworkConfigError",
    "NetworkError",
    "OpsError",
    "PointNet2Backbone",
    "SAStageSpec",
    "SetAbstraction",
    "SharedMLP",
    "count_parameters",
    "fold_batchnorm",
    "project_orthogonal",
]
