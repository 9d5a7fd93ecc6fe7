"""The multi-mask loss of paper V (eqs. 5-9): score, category, normal and rotation terms.

torch only: nothing here imports lightning, hydra, pybullet or rerun.
"""

from __future__ import annotations

from graspnet2.losses.errors import LossConfigError, LossInputError
from graspnet2.losses.multi_mask import (
    CATEGORY_LOSSES,
    NORMALIZATIONS,
    TERMS,
    GraspPrediction,
    LossConfig,
    LossWeights,
    MultiMaskLoss,
    MultiMaskLossFn,
    category_term,
    multi_mask_loss,
    normal_term,
    rotation_term,
    score_term,
)

__all__ = [
    "CATEGORY_LOSSES",
    "NORMALIZATIONS",
    "TERMS",
    "GraspPrediction",
    "LossConfig",
    "LossConfigError",
    "LossInputError",
    "LossWeights",
    "MultiMaskLoss",
    "MultiMaskLossFn",
    "category_term",
    "multi_mask_loss",
    "normal_term",
    "rotation_term",
    "score_term",
]
