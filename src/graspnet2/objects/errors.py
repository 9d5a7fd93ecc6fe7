"""The errors raised for unusable object meshes and malformed object-set configurations."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class InvalidMeshError(Graspnet2Error, ValueError):
    """An object mesh cannot be used for grasp planning (non-finite, open, wrong units, ...).

    Attributes:
        name: the object's name in its object set.
        reason: what is wrong and, where known, how to fix it.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"object {name!r}: {reason}")
        self.name = name
        self.reason = reason

    # keep (name, reason) through pickling (process-pool workers)
    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        return (type(self), (self.name, self.reason))


class ObjectSetError(Graspnet2Error, ValueError):
    """An object-set configuration is malformed (unknown kind, bad field, impossible range)."""
