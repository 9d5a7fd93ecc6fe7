"""The error raised for an impossible optimiser or scheduler configuration."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class OptimConfigError(Graspnet2Error, ValueError):
    """An optimiser or learning-rate schedule value is unknown or out of range."""
