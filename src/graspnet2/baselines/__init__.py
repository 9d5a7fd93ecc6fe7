"""The baselines the network is compared with: everything of each baseline lives here.

* the paper's sampling baselines (VI.A), PointNetGPD (GPG sampling) and GQ-CNN (antipodal +
  CEM): samplers (:mod:`.sampling`), classifier inputs (:mod:`.features`), the classifier
  networks (:mod:`.networks`), their training data and LightningModule (:mod:`.training`) and
  the grasp policies built from a trained checkpoint (:mod:`.planners`);
* the sampling-free top-down heuristic :class:`.highest_point.HighestPointPlanner`.

Every policy follows the one grasp-policy interface of :mod:`graspnet2.eval.grasp_planner`, and
``graspnet2.pipelines.grasp_planners`` builds them from ``grasp_planner`` config nodes. This package
sits above ``eval`` (it uses the analytic grasp check to label training candidates) and below
``pipelines``; ``import graspnet2.baselines`` loads numpy and scipy only (torch with the
networks).
"""

from graspnet2.baselines.antipodal import AntipodalConfig, sample_antipodal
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
from graspnet2.baselines.gpg import GPGConfig, sample_gpg
from graspnet2.baselines.sampling import Candidates

#: The trained baselines: network kinds of :data:`.networks.BASELINE_NETS` (a checkpoint's
#: ``net_kind``), each with a planner built from its checkpoint (conf/grasp_planner/KIND.yaml:
#: ``_target_: graspnet2.baselines.planners.<Kind>Planner.from_checkpoint``).
BASELINE_KINDS = ("pointnetgpd", "gqcnn")

__all__ = [
    "BASELINE_KINDS",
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
