"""The error raised for an impossible optimiser, schedule or LightningModule setting."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class LitConfigError(Graspnet2Error, ValueError):
    """An optimiser, learning-rate schedule or module value is unknown or out of range."""
