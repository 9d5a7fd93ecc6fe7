"""Grasp quality from contacts: friction cones, Ferrari-Canny epsilon, labels (numpy/scipy only)."""

from graspnet2.quality.errors import GraspQualityError
from graspnet2.quality.ferrari_canny import (
    ferrari_canny,
    ferrari_canny_no_torsion,
    ferrari_canny_per_facet_qp,
)
from graspnet2.quality.labels import (
    GraspQuality,
    GraspQualityConfig,
    reference_quality,
    score_grasps,
)
from graspnet2.quality.prefilter import two_contact_prefilter

__all__ = [
    "GraspQuality",
    "GraspQualityConfig",
    "GraspQualityError",
    "ferrari_canny",
    "ferrari_canny_no_torsion",
    "ferrari_canny_per_facet_qp",
    "reference_quality",
    "score_grasps",
    "two_contact_prefilter",
]
