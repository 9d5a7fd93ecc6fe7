"""Dropping objects into an invisible tote and letting them settle (paper IV.B, Algorithm 1 step 3).

World frame: z up, the ground plane is z = 0 and the tote's 200 x 200 mm footprint is centred on
the origin (o_w of the paper). The tote is four static wall boxes that are removed once the pile
has settled, as in the paper, where the tote only limits the scene to 200 x 200 mm and is not part
of the scene that is labelled or rendered.

Each simulation uses its own pybullet client in DIRECT mode (never the global client), so scenes
can be dropped in parallel processes and a fixed ``rng`` seed gives the same scene.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from graspnet2.objects import ObjectMesh
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.tote_physics import _release_pose, _TotePhysics
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)

#: Rounds of "remove the objects outside the footprint, settle again".
_REMOVAL_ROUNDS = 4


@frozen_config(SimConfigError, coerce=True)
class DropConfig:
    """How a scene is dropped into the tote and when it counts as settled (SI units).

    Attributes:
        min_objects: fewest objects per scene (the paper draws m uniformly in [1, 8]).
        max_objects: most objects per scene.
        tote_size_m: inner side of the square tote footprint, metres (paper: 200 mm).
        wall_height_m: height of the invisible tote walls, metres. In 40 drops of 8 objects no
            object bounced over walls of 0.12 m or more; 2.2 % did over 8 cm, 13 % over 4 cm
            (docs/simulation.md).
        wall_thickness_m: thickness of the wall boxes, metres.
        density_kg_m3: uniform density of every object (paper: 0.5 g/cm^3).
        drop_height_range_m: (min, max) gap between the lowest point of a newly released object
            and the top of the pile below it (the ground when empty), metres.
        lateral_friction: Coulomb friction coefficient of objects, ground and walls.
        spinning_friction: torsional friction coefficient (metres, pybullet's unit).
        rolling_friction: rolling friction coefficient (metres); a little helps round blobs stop.
        restitution: coefficient of restitution of every body.
        collision_margin_m: Bullet's collision margin of the object shapes, metres; resting
            objects float about this far above what they rest on (pybullet's default is 1 mm).
        timestep_s: physics step, seconds.
        solver_iterations: constraint solver iterations per step.
        release_max_steps: at most this many steps between the release of two objects (the next
            one is released earlier when everything is at rest).
        settle_max_steps: cap on the steps of each settling phase (with walls, without walls).
        settle_velocity_threshold: at rest when every body's linear speed is below this, m/s ...
        settle_angular_threshold: ... and its angular speed below this, rad/s ...
        settle_checks: ... at this many consecutive checks ...
        settle_check_every: ... made every this many steps.
        footprint_tolerance_m: an object whose centre of mass is farther than tote/2 + this from
            the tote centre along x or y is removed from the scene.
        min_com_z_m: an object whose centre of mass ends below this height fell through the
            ground and is removed, metres.
    """

    min_objects: int = checked(1, ge=1, le="max_objects")
    max_objects: int = checked(8, ge=1)
    tote_size_m: float = checked(0.2, gt=0)
    wall_height_m: float = checked(0.16, gt=0)
    wall_thickness_m: float = checked(0.02, gt=0)
    density_kg_m3: float = checked(500.0, gt=0)
    drop_height_range_m: tuple[float, float] = checked((0.05, 0.25), ge=0, ordered=True)
    lateral_friction: float = checked(0.5, ge=0)
    spinning_friction: float = checked(0.001, ge=0)
    rolling_friction: float = checked(0.0002, ge=0)
    restitution: float = checked(0.0, ge=0)
    collision_margin_m: float = checked(0.0005, ge=0)
    timestep_s: float = checked(1.0 / 240.0, gt=0, le=0.05, unit="s")
    solver_iterations: int = checked(50, ge=1)
    release_max_steps: int = checked(240, ge=0)
    settle_max_steps: int = checked(2400, ge=0)
    settle_velocity_threshold: float = checked(0.005, gt=0)
    settle_angular_threshold: float = checked(0.05, gt=0)
    settle_checks: int = checked(3, ge=1)
    settle_check_every: int = checked(10, ge=1)
    footprint_tolerance_m: float = checked(0.01, ge=0)
    min_com_z_m: float = checked(-0.01)

    def sample_object_count(self, rng: np.random.Generator) -> int:
        """The object count m, uniform in [min_objects, max_objects] (paper: m in {1, ..., 8})."""
        return int(rng.integers(self.min_objects, self.max_objects + 1))


@dataclass(frozen=True)
class DropStats:
    """What a drop cost and how it ended.

    Attributes:
        steps: physics steps simulated in all.
        sim_seconds: ``steps * timestep``, seconds of simulated time.
        wall_seconds: wall-clock time of the whole drop, seconds.
        settled: whether the last settling phase reached rest before its step cap.
        escaped_with_walls: objects outside the footprint while the walls were still up (they
            bounced over the walls).
        lost_without_walls: objects that left the footprint after the walls were removed.
    """

    steps: int = 0
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    settled: bool = True
    escaped_with_walls: int = 0
    lost_without_walls: int = 0


@dataclass(frozen=True, eq=False)
class DroppedScene:
    """The objects at rest after a drop, in the world frame (metres).

    Attributes:
        object_names: names of the kept objects, in input order.
        indices: (m,) int64 positions of the kept objects in the input sequence.
        T_world_obj: (m, 4, 4) resting poses of the OBJECT frame (the frame of ``ObjectMesh.mesh``),
            so ``obj.mesh.copy().apply_transform(T_world_obj[k])`` is where object k rests.
        removed: (name, reason) of every object dropped from the scene.
        stats: the drop's cost and outcome.
    """

    object_names: tuple[str, ...]
    indices: np.ndarray
    T_world_obj: np.ndarray
    removed: tuple[tuple[str, str], ...] = ()
    stats: DropStats = field(default_factory=DropStats)

    def __len__(self) -> int:
        return len(self.object_names)

    @property
    def empty(self) -> bool:
        """True when no object is left: the caller should skip the scene (see ``skip_reason``)."""
        return len(self.object_names) == 0

    @property
    def skip_reason(self) -> str | None:
        """Why the scene is unusable (None when it has objects)."""
        if not self.empty:
            return None
        details = "; ".join(f"{name}: {reason}" for name, reason in self.removed)
        return f"all {len(self.removed)} objects were removed ({details})"

    def placed_meshes(
        self, objects: Sequence[ObjectMesh]
    ) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
        """(mesh in its object frame, T_world_obj) of each kept object, for rendering/labelling.

        Args:
            objects: the same sequence that was passed to :func:`drop_scene`.
        """
        return [
            (objects[int(i)].mesh, T) for i, T in zip(self.indices, self.T_world_obj, strict=True)
        ]


def drop_scene(
    objects: Sequence[ObjectMesh],
    config: DropConfig,
    rng: np.random.Generator,
    *,
    T_world_obj_init: np.ndarray | None = None,
) -> DroppedScene:
    """Drop ``objects`` into the tote one after another, let them settle, remove the walls.

    Each object gets a uniformly random orientation and is released with its lowest point
    ``drop_height_range_m`` above the top of the pile (the ground at first), at a random position
    whose footprint lies inside the tote walls; the next object is released when everything is at
    rest (or after ``release_max_steps``). Once all are in, the scene settles, the walls are
    removed and it settles again. Objects whose centre of mass is then outside the tote footprint
    (or below the ground) are removed from the simulation and the rest settles once more.

    Dynamic bodies use the convex collision pieces as one compound shape (the convex hull of
    ``mesh`` when there are none), mass = volume x density and the inertia tensor of ``mesh``.

    Args:
        objects: the objects of this scene (the caller draws how many and which).
        config: drop settings.
        rng: the only source of randomness; a fixed seed gives the same scene.
        T_world_obj_init: optional (m, 4, 4) start poses of the object frames; all objects are
            then placed at once at these poses (walls up) instead of being dropped at random.

    Returns:
        The kept objects and their resting poses; ``empty`` when nothing is left.

    Raises:
        SimConfigError: no objects, more than ``config.max_objects``, or malformed start poses.
    """
    T_world_obj_init = _checked_drop_inputs(objects, config, T_world_obj_init)
    t_start = time.perf_counter()
    with _TotePhysics(config) as sim:
        _place_objects(sim, objects, config, rng, T_world_obj_init)
        escaped, settled = _settle_and_remove_walls(sim, config)
        removed, settled = _remove_outside_footprint(sim, config, escaped, settled)
        kept = [i for i in range(len(objects)) if i not in removed]
        poses = np.stack([sim.T_world_obj(i) for i in kept]) if kept else np.zeros((0, 4, 4))
        steps = sim.steps
    if not settled:
        log.warning("drop did not come to rest within %d steps", config.settle_max_steps)
    stats = DropStats(
        steps=steps,
        sim_seconds=steps * config.timestep_s,
        wall_seconds=time.perf_counter() - t_start,
        settled=settled,
        escaped_with_walls=len(escaped),
        lost_without_walls=len(set(removed) - escaped),
    )
    scene = DroppedScene(
        object_names=tuple(objects[i].name for i in kept),
        indices=np.asarray(kept, dtype=np.int64),
        T_world_obj=poses,
        removed=tuple((objects[i].name, removed[i]) for i in sorted(removed)),
        stats=stats,
    )
    if scene.empty:
        log.info("dropped scene is empty: %s", scene.skip_reason)
    return scene


def _checked_drop_inputs(
    objects: Sequence[ObjectMesh], config: DropConfig, T_world_obj_init: np.ndarray | None
) -> np.ndarray | None:
    """The start poses as float64 (or None); refuse no objects, too many, or malformed poses."""
    if len(objects) == 0:
        raise SimConfigError("drop_scene needs at least one object")
    if len(objects) > config.max_objects:
        raise SimConfigError(
            f"{len(objects)} objects exceed max_objects={config.max_objects} of the drop config"
        )
    if T_world_obj_init is not None:
        T_world_obj_init = np.asarray(T_world_obj_init, dtype=np.float64)
        if T_world_obj_init.shape != (len(objects), 4, 4):
            raise SimConfigError(
                f"T_world_obj_init must have shape ({len(objects)}, 4, 4), "
                f"got {T_world_obj_init.shape}"
            )
    return T_world_obj_init


def _place_objects(
    sim: _TotePhysics,
    objects: Sequence[ObjectMesh],
    config: DropConfig,
    rng: np.random.Generator,
    T_world_obj_init: np.ndarray | None,
) -> None:
    """Release the objects one after another above the pile, or place them all at the poses."""
    if T_world_obj_init is None:
        for obj in objects:
            sim.add(obj, _release_pose(obj, config, rng, sim.pile_top()))
            sim.settle(config.release_max_steps)
    else:
        for obj, T in zip(objects, T_world_obj_init, strict=True):
            sim.add(obj, T)


def _settle_and_remove_walls(sim: _TotePhysics, config: DropConfig) -> tuple[set[int], bool]:
    """Settle with the walls, note who escaped, remove the walls, settle: (escaped, settled)."""
    sim.settle(config.settle_max_steps)
    escaped = set(sim.outside_footprint())
    sim.remove_walls()
    settled = sim.settle(config.settle_max_steps)
    return escaped, settled


def _remove_outside_footprint(
    sim: _TotePhysics, config: DropConfig, escaped: set[int], settled: bool
) -> tuple[dict[int, str], bool]:
    """({removed object: reason}, settled) after the rounds of removal and settling again."""
    removed: dict[int, str] = {}
    for round_ in range(_REMOVAL_ROUNDS):  # a removal can let a neighbour roll out
        new = {i: r for i, r in sim.outside_footprint().items() if i not in removed}
        if not new:
            break
        for i, reason in new.items():
            when = "bounced over the walls" if i in escaped else "left after the walls went"
            removed[i] = f"{reason} ({when})"
            sim.remove(i)
        # the last round removes without settling again: the rest may not be at rest
        last = round_ == _REMOVAL_ROUNDS - 1
        settled = False if last else sim.settle(config.settle_max_steps)
    return removed, settled
