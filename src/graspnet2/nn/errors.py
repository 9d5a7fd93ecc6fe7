"""The errors raised for malformed network configurations and op inputs."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class NetworkError(Graspnet2Error, ValueError):
    """Base class of the errors of ``graspnet2.nn``."""


class NetworkConfigError(NetworkError):
    """A backbone, head or network configuration has an unknown key or an impossible value."""


class OpsError(NetworkError):
    """A point-cloud op got inputs of the wrong shape, dtype or device, or an unknown path."""
