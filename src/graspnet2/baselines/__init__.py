"""The paper's sampling baselines (VI.A): PointNetGPD (GPG sampling) and GQ-CNN (antipodal + CEM).

Samplers (:mod:`.sampling`), classifier inputs (:mod:`.features`) and the planners
(:mod:`.planners`), which follow the one planner interface of :mod:`graspnet2.eval.planner`.
"""

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import (
    DepthCropConfig,
    PointCloudFeatureConfig,
    TopDownConfig,
    TopDownImage,
    gqcnn_features,
    pointnetgpd_features,
    render_topdown,
)
from graspnet2.baselines.sampling import (
    AntipodalConfig,
    Candidates,
    GPGConfig,
    sample_antipodal,
    sample_gpg,
)

__all__ = [
    "AntipodalConfig",
    "BaselineError",
    "Candidates",
    "DepthCropConfig",
    "GPGConfig",
    "PointCloudFeatureConfig",
    "TopDownConfig",
    "TopDownImage",
    "gqcnn_features",
    "pointnetgpd_features",
    "render_topdown",
    "sample_antipodal",
    "sample_gpg",
]
