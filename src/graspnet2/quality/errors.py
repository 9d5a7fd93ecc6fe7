"""The error raised for malformed grasp-quality inputs and configurations."""

from graspnet2.exceptions import Graspnet2Error


class GraspQualityError(Graspnet2Error, ValueError):
    """Contacts, normals or quality settings are malformed (shape, NaN, impossible value)."""
