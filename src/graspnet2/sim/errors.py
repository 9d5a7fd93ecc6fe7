"""The errors raised by the simulation layer for impossible configurations and inputs."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class SimConfigError(Graspnet2Error, ValueError):
    """A simulation, rendering or observation setting is impossible (negative, reversed, ...)."""


class RenderError(Graspnet2Error, RuntimeError):
    """A rendering backend is unavailable or returned an unusable image."""
