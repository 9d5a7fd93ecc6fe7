"""Grasp quality from contacts: friction cones, Ferrari-Canny epsilon, scores (numpy/scipy only)."""

from graspnet2.quality.errors import GraspQualityError
from graspnet2.quality.ferrari_canny import (
    ferrari_canny,
    ferrari_canny_no_torsion,
    ferrari_canny_per_facet_qp,
)
from graspnet2.quality.prefilter import two_contact_prefilter
from graspnet2.quality.scores import (
    GraspQuality,
    GraspQualityConfig,
    closure_scores,
    force_closure,
    reference_quality,
    score_grasps,
    score_grasps_lazily,
    soft_q_fc,
    stages_quality,
)

__all__ = [
    "GraspQuality",
    "GraspQualityConfig",
    "GraspQualityError",
    "ferrari_canny",
    "ferrari_canny_no_torsion",
    "ferrari_canny_per_facet_qp",
    "closure_scores",
    "force_closure",
    "reference_quality",
    "score_grasps",
    "score_grasps_lazily",
    "soft_q_fc",
    "stages_quality",
    "two_contact_prefilter",
]
