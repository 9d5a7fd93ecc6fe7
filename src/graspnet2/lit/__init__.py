"""The LightningModule of grasp training, its typed optimiser settings and masked metrics.

``LossConfig`` and ``LossWeights`` are re-exported from :mod:`graspnet2.losses` so that a training
pipeline finds every typed setting of the module here.
"""

from __future__ import annotations

from graspnet2.lit.config import (
    OPTIMIZERS,
    PAPER_WEIGHT_DECAY,
    SCHEDULERS,
    DistillConfig,
    OptimizerConfig,
    SchedulerConfig,
)
from graspnet2.lit.errors import LitConfigError
from graspnet2.lit.metrics import GraspMetrics, normal_angle_deg, rotation_angle_deg
from graspnet2.lit.module import GraspLitModule, plain_hparams
from graspnet2.losses import LossConfig, LossWeights

__all__ = [
    "OPTIMIZERS",
    "PAPER_WEIGHT_DECAY",
    "SCHEDULERS",
    "DistillConfig",
    "GraspLitModule",
    "GraspMetrics",
    "LossConfig",
    "LossWeights",
    "LitConfigError",
    "OptimizerConfig",
    "SchedulerConfig",
    "normal_angle_deg",
    "plain_hparams",
    "rotation_angle_deg",
]
