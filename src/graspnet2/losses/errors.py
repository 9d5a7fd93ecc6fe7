"""The error raised for an impossible loss configuration."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class LossConfigError(Graspnet2Error, ValueError):
    """A loss configuration value is unknown or out of range (the message says which)."""


class LossInputError(Graspnet2Error, ValueError):
    """Predictions, labels and masks given to the loss do not have matching shapes."""
