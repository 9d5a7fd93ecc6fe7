"""A persistent clutter-removal world: a tote of objects, a camera and the floating gripper.

World frame = the scene frame of training and of the planners: the tote's footprint centred on
the origin, ground z = 0, z up, metres. Two ways to build a scene (VGN's two scenarios):

* ``"pile"``: the objects are dropped into the tote one after another exactly as in data
  generation (``sim/drop.py``: random orientation, released above the pile, settled), then the
  walls are removed and the pile settles again (VGN removes its box the same way).
* ``"packed"``: VGN's packed scene: each object stands in its file frame's upright orientation
  (object z up) with a random yaw, on the ground, at a random position whose footprint lies in
  the tote; a placement that overlaps an object already there is undone and retried (at most
  ``packed_tries_per_object`` times, then that object is left out).

Objects that leave the workspace are removed, as VGN's ``remove_and_wait`` does: after the scene
is built and after every grasp the world settles, and every object whose centre of mass is then
outside the tote footprint (plus ``drop.footprint_tolerance_m``) or below the ground is removed
(repeatedly, since a removal can let a neighbour roll). Those removed while building the scene
are not part of the round (VGN counts the objects after its reset); those removed after a grasp
are recorded in :attr:`ClutterWorld.lost` with ``during="attempt"`` and are NOT counted as
cleared: only held objects count (VGN's "percent cleared" counts successful grasps).

Everything is deterministic given the ``rng``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from graspnet2.geometry.camera import CameraIntrinsics, sample_camera_pose
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.sim.drop import DropConfig
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.gripper import GraspOutcome, SimGripper, SimGripperConfig
from graspnet2.sim.gripper_config import at_world_timestep
from graspnet2.sim.observe import Observation, ObserveConfig, observe
from graspnet2.sim.render import make_renderer
from graspnet2.sim.tote_physics import _release_pose, _TotePhysics
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)

#: Scene kinds of :class:`ClutterWorldConfig`.
SCENE_KINDS = ("pile", "packed")
#: Rounds of "settle, remove what left the workspace".
_REMOVAL_ROUNDS = 4
#: Packed placements start this far above the ground (no initial contact with it), metres.
_PACKED_LIFT_M = 0.002


@frozen_config(SimConfigError, coerce=True)
class ClutterWorldConfig:
    """How a clutter world is built, observed and grasped in (metres, degrees, seconds).

    Attributes:
        scene: "pile" or "packed" (module docstring).
        drop: tote size, wall height, physics and settling (``sim/drop.py``); its object-count
            fields are not used (the caller passes the objects).
        packed_tries_per_object: placements tried per object in a packed scene.
        settle_after_grasp_max_steps: cap on the settling after a grasp, physics steps.
        camera_distance_range_m: (min, max) camera-to-tote-centre distance.
        camera_elevation_range_deg: (min, max) camera elevation above the ground plane; the
            defaults are those of data generation.
        camera_azimuth_range_deg: (min, max) azimuth; give min = max for a fixed camera.
        intrinsics: the depth camera (640 x 480, RealSense-like).
        observe: crop, renderer and the optional depth noise model.
        gripper: grasp execution settings (run at ``drop``'s ``timestep_s``).
    """

    scene: str = checked(
        "pile",
        choices=SCENE_KINDS,
        message="unknown clutter scene {value}; choose one of {options}",
    )
    drop: DropConfig = field(default_factory=DropConfig)
    packed_tries_per_object: int = checked(3, ge=1)
    settle_after_grasp_max_steps: int = checked(720, ge=1)
    camera_distance_range_m: tuple[float, float] = checked((0.5, 0.8), gt=0, ordered=True)
    camera_elevation_range_deg: tuple[float, float] = checked(
        (40.0, 90.0), ge=-90, le=90, ordered=True
    )
    camera_azimuth_range_deg: tuple[float, float] = checked((0.0, 360.0), ordered=True)
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    observe: ObserveConfig = field(default_factory=ObserveConfig)
    gripper: SimGripperConfig = field(default_factory=SimGripperConfig)

    def __post_init__(self) -> None:
        at_world_timestep(self.gripper, self.drop.timestep_s)  # a step it would not run at
        if abs(self.observe.tote_size_m - self.drop.tote_size_m) > 1e-9:
            raise SimConfigError(
                f"observe.tote_size_m {self.observe.tote_size_m} differs from drop.tote_size_m "
                f"{self.drop.tote_size_m}: the crop must be the tote"
            )


@dataclass(frozen=True)
class LostObject:
    """An object removed from the world without being grasped.

    Attributes:
        index: its index in the world's object list.
        name: its name.
        reason: why (e.g. "outside the tote footprint: ...", "no collision-free placement").
        during: "setup" (building the scene) or "attempt" (after a grasp attempt).
    """

    index: int
    name: str
    reason: str
    during: str


class ClutterWorld:
    """Objects in a tote that a planner clears one grasp at a time (see the module docstring).

    Args:
        objects: the objects of this round, in the order they are dropped/placed.
        gripper: the gripper geometry and force limit.
        config: scene, camera and execution settings.
        rng: the only randomness (placements, cameras, depth noise).

    Object indices everywhere are positions in ``objects``. Use as a context manager (or call
    :meth:`close`) to free the physics client.
    """

    def __init__(
        self,
        objects: Sequence[ObjectMesh],
        gripper: GripperSpec,
        config: ClutterWorldConfig,
        rng: np.random.Generator,
    ) -> None:
        if len(objects) == 0:
            raise SimConfigError("a clutter world needs at least one object")
        self.objects = list(objects)
        self.config = config
        self.rng = rng
        self.lost: list[LostObject] = []
        self._phys = _TotePhysics(config.drop)
        self._index: dict[int, int] = {}  # object index -> index in _TotePhysics
        try:
            if config.scene == "pile":
                self._build_pile()
            else:
                self._build_packed()
            self._settle_and_remove_outside("setup", config.drop.settle_max_steps)
            step = at_world_timestep(config.gripper, config.drop.timestep_s)
            self.gripper = SimGripper(self._phys.client, gripper, step)
        except BaseException:
            self._phys.close()
            raise
        self.num_placed = len(self._index)
        self.gripper_steps = 0
        log.debug(
            "%s scene with %d of %d objects (%s)",
            config.scene,
            self.num_placed,
            len(self.objects),
            ", ".join(f"{o.name}: {o.reason}" for o in self.lost) or "none lost",
        )

    # ----------------------------------------------------------------- lifetime
    def __enter__(self) -> ClutterWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the physics client and delete its temporary files; the world is done."""
        self._phys.close()

    # ----------------------------------------------------------------- building
    def _build_pile(self) -> None:
        phys, cfg = self._phys, self.config.drop
        for k, obj in enumerate(self.objects):
            self._index[k] = len(phys.T_body_obj)
            phys.add(obj, _release_pose(obj, cfg, self.rng, phys.pile_top()))
            phys.settle(cfg.release_max_steps)
        phys.settle(cfg.settle_max_steps)
        phys.remove_walls()

    def _build_packed(self) -> None:
        phys, cfg = self._phys, self.config.drop
        phys.remove_walls()
        half = 0.5 * cfg.tote_size_m
        c = phys.client
        for k, obj in enumerate(self.objects):
            hull = np.asarray(obj.mesh.convex_hull.vertices)
            for _ in range(self.config.packed_tries_per_object):
                R = Rotation.from_rotvec([0.0, 0.0, self.rng.uniform(0.0, 2.0 * np.pi)])
                rotated = hull @ R.as_matrix().T
                lo, hi = rotated.min(axis=0), rotated.max(axis=0)
                T = np.eye(4)
                T[:3, :3] = R.as_matrix()
                for axis in (0, 1):
                    a, b = -half - lo[axis], half - hi[axis]
                    T[axis, 3] = self.rng.uniform(a, b) if a < b else 0.5 * (a + b)
                T[2, 3] = _PACKED_LIFT_M - lo[2]
                index = len(phys.T_body_obj)
                phys.add(obj, T)
                body = phys.bodies[index]
                others = [phys.bodies[self._index[j]] for j in self._index]
                if not any(_penetrates(c, body, other) for other in others):
                    self._index[k] = index
                    phys.settle(cfg.release_max_steps)
                    break
                phys.remove(index)
            else:
                self.lost.append(
                    LostObject(k, obj.name, "no collision-free upright placement", "setup")
                )

    def _settle_and_remove_outside(self, during: str, max_steps: int) -> None:
        phys = self._phys
        inverse = {p: k for k, p in self._index.items()}
        for _ in range(_REMOVAL_ROUNDS):
            phys.settle(max_steps)
            out = phys.outside_footprint()
            if not out:
                return
            for p, reason in out.items():
                k = inverse[p]
                self.lost.append(LostObject(k, self.objects[k].name, reason, during))
                phys.remove(p)
                del self._index[k]
        # still moving objects may leave later; they are caught after the next grasp

    # ----------------------------------------------------------------- state
    @property
    def remaining(self) -> list[int]:
        """Indices of the objects still in the world, ascending."""
        return sorted(self._index)

    @property
    def num_remaining(self) -> int:
        """The number of placed objects not yet removed or lost."""
        return len(self._index)

    @property
    def physics_steps(self) -> int:
        """Physics steps simulated so far (building, settling and grasps)."""
        return self._phys.steps + self.gripper_steps

    def lost_during(self, during: str) -> list[LostObject]:
        """The objects lost ``during`` ``"setup"`` or ``"attempt"``, in the order they were lost."""
        return [o for o in self.lost if o.during == during]

    def body(self, index: int) -> int:
        """The pybullet body id of object ``index``."""
        return self._phys.bodies[self._index[index]]

    def T_world_obj(self, index: int) -> np.ndarray:
        """(4, 4) current pose of object ``index``'s mesh frame in the world."""
        return self._phys.T_world_obj(self._index[index])

    def placed_meshes(self) -> list[tuple]:
        """(mesh in its object frame, T_world_obj) of the remaining objects, ascending index."""
        return [(self.objects[k].mesh, self.T_world_obj(k)) for k in self.remaining]

    # ----------------------------------------------------------------- actions
    def sample_camera(self) -> np.ndarray:
        """(4, 4) a random T_world_cam looking at the tote centre (from the world's rng)."""
        cfg = self.config
        return sample_camera_pose(
            self.rng,
            np.zeros(3),
            cfg.camera_distance_range_m,
            cfg.camera_elevation_range_deg,
            cfg.camera_azimuth_range_deg,
        )

    def observe(self, T_world_cam: np.ndarray | None = None) -> Observation:
        """One depth view of the remaining objects, cropped to the tote (``sim.observe``).

        Args:
            T_world_cam: (4, 4) camera pose; None samples one (:meth:`sample_camera`).

        Returns:
            The observation; its ``segment`` / ``segment_image`` ids are object indices of this
            world (-1 ground, -2 nothing).
        """
        if T_world_cam is None:
            T_world_cam = self.sample_camera()
        remaining = self.remaining
        cfg = self.config
        with make_renderer(self.placed_meshes(), cfg.observe.render) as renderer:
            obs = observe(renderer, T_world_cam, cfg.intrinsics, cfg.observe, self.rng)
        lookup = np.asarray([-2, -1, *remaining], dtype=np.int16)  # id + 2 -> object index
        return dataclasses.replace(
            obs,
            segment=lookup[obs.segment.astype(np.int64) + 2],
            segment_image=lookup[obs.segment_image.astype(np.int64) + 2],
        )

    def remove(self, index: int) -> None:
        """Take object ``index`` out of the world (e.g. the one a grasp held)."""
        if index not in self._index:
            raise SimConfigError(f"object {index} is not in the world (remaining {self.remaining})")
        self._phys.remove(self._index.pop(index))

    def execute_grasp(self, T_world_grasp: np.ndarray) -> GraspOutcome:
        """Execute one grasp; remove the held object; settle; remove what left the workspace.

        Args:
            T_world_grasp: (4, 4) grasp pose in the world (= scene) frame, metres.

        Returns:
            The gripper's outcome with ``held_object`` set to the index of the held object and
            ``approach_objects`` to what the approach touched.
        """
        bodies = {self.body(k): k for k in self.remaining}
        outcome = self.gripper.execute_grasp(T_world_grasp, object_bodies=set(bodies))
        self.gripper_steps += outcome.steps
        # what stopped an approach short, in the caller's terms (-1: the ground, no object)
        touched = tuple(sorted({bodies.get(b, -1) for b in outcome.approach_contacts}))
        outcome = dataclasses.replace(outcome, approach_objects=touched)
        if outcome.success and outcome.held_body is not None:
            held = bodies[outcome.held_body]
            outcome = dataclasses.replace(outcome, held_object=held)
            self.remove(held)
        self.gripper.park()
        self._settle_and_remove_outside("attempt", self.config.settle_after_grasp_max_steps)
        return outcome

    @property
    def client(self) -> BulletClient:
        """The physics client (for tests and debugging)."""
        return self._phys.client


def _penetrates(client: BulletClient, a: int, b: int) -> bool:
    """Whether bodies ``a`` and ``b`` overlap (closest-point distance below zero)."""
    return any(p[8] < 0.0 for p in client.getClosestPoints(a, b, distance=0.0))
