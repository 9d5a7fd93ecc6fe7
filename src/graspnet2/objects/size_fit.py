"""Rescaling objects at load time so that they fit the gripper.

The procedural random_urdfs shapes have no true size (their URDFs scale every mesh by an
arbitrary 0.015): at that scale 41 % of them are wider than the paper gripper's 60 mm opening
on every axis, so they get no grasp at all. A :class:`SizeFitConfig` draws, per object, a
target smallest width inside a range relative to the gripper's maximum opening and scales the
whole object (planning surface and collision pieces, about the object-frame origin) to it.

The draw is seeded by ``(seed, object name)``: the same object gets the same size in every
process, run and stage (planning, scenes, evaluation), whatever the order of loading.
"""

from __future__ import annotations

import zlib
from dataclasses import field, replace

import numpy as np

from graspnet2.objects.errors import ObjectSetError
from graspnet2.objects.mesh import ObjectMesh
from graspnet2.validation import checked, frozen_config, spec


@frozen_config(ObjectSetError, prefix="size_fit.")
class SizeFitConfig:
    """Per-object rescaling to a smallest width inside a fraction range of the opening.

    Attributes:
        max_opening_m: the gripper's maximum opening, metres (the configs interpolate
            ``${gripper.max_opening_m}``).
        min_fraction: lower end of the smallest-width draw, as a fraction of the opening.
        max_fraction: upper end of the draw (below 1: every object fits between the jaws).
        seed: seeds the per-object draws (together with the object name).
    """

    max_opening_m: float = field(
        metadata=spec(ge=0.005, le=0.5, unit="m", note="the gripper's opening, in metres")
    )
    min_fraction: float = checked(0.3, gt=0, le="max_fraction")
    max_fraction: float = checked(0.9, gt=0, le=1.5)
    seed: int = 0

    def target_min_width_m(self, name: str) -> float:
        """The smallest width object ``name`` is scaled to, metres (deterministic)."""
        rng = np.random.default_rng([int(self.seed), zlib.crc32(name.encode())])
        fraction = rng.uniform(float(self.min_fraction), float(self.max_fraction))
        return float(fraction * float(self.max_opening_m))


def fit_to_gripper(obj: ObjectMesh, config: SizeFitConfig) -> ObjectMesh:
    """``obj`` scaled about its frame's origin so its smallest width is the seeded target.

    The returned object records the factor applied (``scale``, relative to the object set's own
    size) so that planning databases and reports carry it.
    """
    factor = config.target_min_width_m(obj.name) / obj.min_width_m
    mesh = obj.mesh.copy()
    mesh.apply_scale(factor)
    pieces = []
    for piece in obj.collision_pieces:
        scaled = piece.copy()
        scaled.apply_scale(factor)
        pieces.append(scaled)
    return replace(obj, mesh=mesh, collision_pieces=tuple(pieces), scale=obj.scale * factor)
