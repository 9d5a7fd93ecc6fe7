"""A floating parallel-jaw gripper in a pybullet world: pre-grasp, approach, close, lift, check.

The gripper is ``GripperSpec.to_urdf``: a palm base link and two prismatic fingers, the base link
frame being the grasp frame at full opening (origin at the fingertip midpoint, x = the opening
axis r, z = the approach direction -n; see ``geometry/gripper.py``). It floats: no arm, no
kinematics, only the grasp pose matters (as in VGN's simulated clutter removal).

How it moves: the palm is held by a JOINT_FIXED constraint to the world whose target pose is
moved along the path, with a large but finite force (``constraint_max_force_n``), as VGN does.
A kinematic gripper (``resetBasePositionAndOrientation`` every step) would teleport into objects
and let the solver resolve arbitrary penetrations with arbitrary impulses, so objects in its way
would be shot out of the pile; a constraint-driven body gives physical contact forces, is
stopped by what it cannot push, and its contacts are reported by the engine like any other body's.
The fingers are position controlled with a force limit (``finger_force_n``, the gripper's
``max_grip_force_n`` unless set), so a grasped object is squeezed with that force, not crushed.

All lengths are metres, times seconds, forces newtons.
"""

from __future__ import annotations

import logging
import math
import tempfile
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.sim.errors import SimConfigError

log = logging.getLogger(__name__)

#: Outcome reasons of :meth:`SimGripper.execute_grasp`.
SUCCESS = "success"
COLLISION_AT_PREGRASP = "collision at pre-grasp"
COLLISION_DURING_APPROACH = "collision during approach"
NOTHING_HELD = "nothing held"
NOT_LIFTED = "object not lifted"

#: The follower finger's force limit, as a multiple of the leader's.
_FOLLOWER_FORCE_FACTOR = 1.5
#: Where the gripper waits between grasps: far from the tote, in the air (it is never rendered).
_PARK_POSITION_M = (2.0, 2.0, 1.0)


@dataclass(frozen=True)
class SimGripperConfig:
    """How the simulated gripper executes a grasp (metres, seconds, newtons).

    Attributes:
        finger_force_n: closing force limit of each finger; None uses the gripper spec's
            ``max_grip_force_n``.
        pregrasp_distance_m: the pre-grasp pose is the grasp pose moved back this far along the
            grasp z axis (against the approach direction).
        approach_speed_m_s: speed of the linear approach from the pre-grasp to the grasp pose.
        lift_m: the grasp is lifted this far along world +z.
        lift_speed_m_s: speed of the lift.
        finger_speed_m_s: largest closing speed of each finger. Faster fingers hit an object
            hard enough to sink into it (40 N at 0.1 m/s: 7 mm into a 40 mm box at 240 Hz,
            which then squeezed it out sideways); at 0.04 m/s the gap on a 40 mm box is 39.8 mm.
        close_max_steps: at most this many steps of closing (the fingers stop earlier when they
            no longer move).
        hold_steps: steps at the top of the lift before the held object is checked.
        min_lift_fraction: an object counts as held when it touches both fingers and its centre
            of mass rose by at least this fraction of ``lift_m``.
        contact_tolerance_m: surfaces closer than this count as touching.
        abort_on_approach_contact: a contact during the approach fails the grasp
            (``"collision during approach"``); when False (default, VGN's ``allow_contact``) the
            approach stops at the contact, which is recorded, and the gripper closes there.
        constraint_max_force_n: force of the constraint that drives the palm.
        finger_lateral_friction: Coulomb friction coefficient of the finger pads (pybullet
            multiplies it by the object's coefficient).
        timestep_s: the physics step the world runs at (to convert speeds to per-step moves).
    """

    finger_force_n: float | None = None
    pregrasp_distance_m: float = 0.07
    approach_speed_m_s: float = 0.1
    lift_m: float = 0.1
    lift_speed_m_s: float = 0.1
    finger_speed_m_s: float = 0.04
    close_max_steps: int = 300
    hold_steps: int = 24
    min_lift_fraction: float = 0.5
    contact_tolerance_m: float = 0.001
    abort_on_approach_contact: bool = False
    constraint_max_force_n: float = 300.0
    finger_lateral_friction: float = 1.0
    timestep_s: float = 1.0 / 240.0

    def __post_init__(self) -> None:
        positive = (
            "pregrasp_distance_m",
            "approach_speed_m_s",
            "lift_m",
            "lift_speed_m_s",
            "finger_speed_m_s",
            "constraint_max_force_n",
            "timestep_s",
        )
        for name in positive:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise SimConfigError(f"gripper {name} must be a finite value > 0, got {value}")
            object.__setattr__(self, name, value)
        if self.finger_force_n is not None:
            force = float(self.finger_force_n)
            if not (math.isfinite(force) and force > 0):
                raise SimConfigError(f"gripper finger_force_n must be > 0 N, got {force}")
            object.__setattr__(self, "finger_force_n", force)
        for name in ("close_max_steps", "hold_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not float(value).is_integer() or value < 0:
                raise SimConfigError(f"gripper {name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not 0.0 < float(self.min_lift_fraction) <= 1.0:
            raise SimConfigError(
                f"gripper min_lift_fraction must be in (0, 1], got {self.min_lift_fraction}"
            )
        for name in ("contact_tolerance_m", "finger_lateral_friction"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise SimConfigError(f"gripper {name} must be finite and >= 0, got {value}")
            object.__setattr__(self, name, value)
        if self.timestep_s > 0.05:
            raise SimConfigError(f"timestep_s {self.timestep_s} s is too coarse (use <= 0.05 s)")


@dataclass(frozen=True)
class GraspOutcome:
    """What one executed grasp did.

    Attributes:
        success: an object was held after the lift.
        reason: :data:`SUCCESS`, :data:`COLLISION_AT_PREGRASP`, :data:`COLLISION_DURING_APPROACH`,
            :data:`NOTHING_HELD` or :data:`NOT_LIFTED`.
        held_body: pybullet body id of the held object (None unless ``success``).
        held_object: index of the held object in the caller's object list (filled in by the
            world that knows the mapping, e.g. ``ClutterWorld``; None otherwise).
        pregrasp_contacts: body ids touching the gripper at the pre-grasp pose.
        approach_contacts: body ids the gripper touched during the approach (it stopped there).
        approach_fraction: how much of the approach was travelled, in [0, 1].
        finger_gap_m: distance between the inner finger faces at the end of the lift.
        steps: physics steps simulated.
    """

    success: bool
    reason: str
    held_body: int | None = None
    held_object: int | None = None
    pregrasp_contacts: tuple[int, ...] = ()
    approach_contacts: tuple[int, ...] = ()
    approach_fraction: float = 0.0
    finger_gap_m: float = float("nan")
    steps: int = 0

    def to_dict(self) -> dict:
        return {
            "success": self.success,
            "reason": self.reason,
            "held_body": self.held_body,
            "held_object": self.held_object,
            "pregrasp_contacts": list(self.pregrasp_contacts),
            "approach_contacts": list(self.approach_contacts),
            "approach_fraction": self.approach_fraction,
            "finger_gap_m": self.finger_gap_m,
            "steps": self.steps,
        }


@dataclass
class _Motion:
    steps: int = 0
    contacts: set[int] = field(default_factory=set)


class SimGripper:
    """The floating gripper in an existing pybullet world.

    Args:
        client: the world's client (the gripper adds one body and one constraint to it).
        spec: gripper geometry and force limit.
        config: execution settings.

    The world must run at ``config.timestep_s``; the caller owns the client and the other bodies.
    """

    def __init__(
        self, client: BulletClient, spec: GripperSpec, config: SimGripperConfig | None = None
    ) -> None:
        self.client = client
        self.spec = spec
        self.config = config or SimGripperConfig()
        self.force_n = (
            self.config.finger_force_n
            if self.config.finger_force_n is not None
            else spec.max_grip_force_n
        )
        self.travel_m = 0.5 * spec.max_opening_m
        with tempfile.TemporaryDirectory(prefix="graspnet2_gripper_") as tmp:
            path = Path(tmp) / "gripper.urdf"
            path.write_text(spec.to_urdf())
            park = _pose_matrix(np.array(_PARK_POSITION_M), np.eye(3))
            self.body = client.loadURDF(
                str(path),
                basePosition=park[:3, 3].tolist(),
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            )
        joints = {
            client.getJointInfo(self.body, j)[1].decode(): j
            for j in range(client.getNumJoints(self.body))
        }
        self.fingers = (joints["finger_pos_joint"], joints["finger_neg_joint"])
        for link in (-1, *self.fingers):
            client.changeDynamics(
                self.body, link, lateralFriction=self.config.finger_lateral_friction
            )
        # pybullet poses a base by its inertial frame: keep the grasp -> inertial offset.
        info = client.getDynamicsInfo(self.body, -1)
        self.T_grasp_com = _pose_matrix(np.array(info[3]), Rotation.from_quat(info[4]).as_matrix())
        self.T_com_grasp = np.linalg.inv(self.T_grasp_com)
        self.constraint = client.createConstraint(
            self.body, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 0]
        )
        self.reset(park)

    # ----------------------------------------------------------------- state
    def T_world_grasp(self) -> np.ndarray:
        """(4, 4) current pose of the grasp frame (the gripper's base link frame)."""
        position, quat = self.client.getBasePositionAndOrientation(self.body)
        T_world_com = _pose_matrix(np.array(position), Rotation.from_quat(quat).as_matrix())
        return T_world_com @ self.T_com_grasp

    def finger_positions(self) -> np.ndarray:
        """(2,) how far each finger has closed from full opening, metres (0 = open)."""
        return np.array([self.client.getJointState(self.body, j)[0] for j in self.fingers])

    def finger_gap_m(self) -> float:
        """Distance between the inner finger faces, metres."""
        return float(self.spec.max_opening_m - self.finger_positions().sum())

    def reset(self, T_world_grasp: np.ndarray) -> None:
        """Teleport the open gripper to ``T_world_grasp`` (no physics step), holding it there."""
        c = self.client
        T_world_com = np.asarray(T_world_grasp, dtype=np.float64) @ self.T_grasp_com
        position, quat = _position_quat(T_world_com)
        c.resetBasePositionAndOrientation(self.body, position, quat)
        c.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for j in self.fingers:
            c.resetJointState(self.body, j, 0.0, 0.0)
        self._hold(T_world_grasp)
        self._drive_fingers(0.0)

    def park(self) -> None:
        """Move the gripper out of the way (between grasps)."""
        self.reset(_pose_matrix(np.array(_PARK_POSITION_M), np.eye(3)))

    def touching(self, tolerance_m: float | None = None) -> set[int]:
        """Bodies closer than ``tolerance_m`` to any part of the gripper (ground included).

        Uses closest-point queries, so it works right after a teleport, without a step.
        """
        tol = self.config.contact_tolerance_m if tolerance_m is None else tolerance_m
        c = self.client
        out = set()
        for k in range(c.getNumBodies()):
            other = c.getBodyUniqueId(k)
            if other == self.body:
                continue
            points = c.getClosestPoints(self.body, other, distance=tol)
            if any(p[8] <= tol for p in points):
                out.add(other)
        return out

    def _finger_contacts(self, finger: int) -> set[int]:
        tol = self.config.contact_tolerance_m
        points = self.client.getContactPoints(bodyA=self.body, linkIndexA=finger)
        return {p[2] for p in points if p[8] <= tol and p[2] != self.body}

    def _contacts(self) -> set[int]:
        tol = self.config.contact_tolerance_m
        points = self.client.getContactPoints(bodyA=self.body)
        return {p[2] for p in points if p[8] <= tol and p[2] != self.body}

    # ----------------------------------------------------------------- motion
    def _hold(self, T_world_grasp: np.ndarray) -> None:
        T_world_com = np.asarray(T_world_grasp, dtype=np.float64) @ self.T_grasp_com
        position, quat = _position_quat(T_world_com)
        self.client.changeConstraint(
            self.constraint,
            jointChildPivot=position,
            jointChildFrameOrientation=quat,
            maxForce=self.config.constraint_max_force_n,
        )

    def _drive_fingers(self, target: float) -> None:
        """Drive the "pos" finger to ``target`` with the force limit; the "neg" finger follows.

        A real parallel gripper's linkage keeps the fingers centred. Two independent
        force-limited fingers fight over an object instead, and the sequential solver lets one
        win and push the object sideways (seen: 12 mm off-centre at 40 N; a JOINT_GEAR
        constraint, VGN's fix, drifted the same way). So the neg finger is a stiff follower of
        the pos finger's position (updated every step by :meth:`_step`): the motion is
        symmetric and the squeeze is limited by the pos finger's force.
        """
        self._finger_target = float(target)
        self.client.setJointMotorControl2(
            self.body,
            self.fingers[0],
            pybullet.POSITION_CONTROL,
            targetPosition=self._finger_target,
            force=self.force_n,
            maxVelocity=self.config.finger_speed_m_s,
        )
        self._follow()

    def _follow(self) -> None:
        q_pos = self.client.getJointState(self.body, self.fingers[0])[0]
        self.client.setJointMotorControl2(
            self.body,
            self.fingers[1],
            pybullet.POSITION_CONTROL,
            targetPosition=q_pos,
            force=_FOLLOWER_FORCE_FACTOR * self.force_n,
            positionGain=1.0,
            maxVelocity=10.0 * self.config.finger_speed_m_s,
        )

    def _step(self) -> None:
        self._follow()
        self.client.stepSimulation()

    def _move_linear(
        self, T_start: np.ndarray, T_goal: np.ndarray, speed: float, stop_on_contact: bool
    ) -> tuple[_Motion, float]:
        """Drive the palm along the straight line from T_start to T_goal (same orientation).

        Returns:
            The motion's steps and contacts, and the fraction of the path commanded.
        """
        motion = _Motion()
        distance = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
        n = max(1, math.ceil(distance / (speed * self.config.timestep_s)))
        T = T_start.copy()
        for k in range(1, n + 1):
            T[:3, 3] = T_start[:3, 3] + (k / n) * (T_goal[:3, 3] - T_start[:3, 3])
            self._hold(T)
            self._step()
            motion.steps += 1
            if stop_on_contact:
                touching = self._contacts()
                if touching:
                    motion.contacts |= touching
                    # stop where it is: no more pushing into what it touched
                    self._hold(self.T_world_grasp())
                    return motion, k / n
        return motion, 1.0

    def _close(self) -> int:
        """Close the fingers until they stop (or ``close_max_steps``); returns the steps."""
        self._drive_fingers(self.travel_m)
        still, steps, last = 0, 0, self.finger_positions()
        for steps in range(1, self.config.close_max_steps + 1):  # noqa: B007
            self._step()
            if steps % 4:
                continue
            now = self.finger_positions()
            moved = float(np.abs(now - last).max())
            last = now
            still = still + 1 if moved < 1e-5 else 0
            if still >= 3:
                break
        return steps

    # ----------------------------------------------------------------- the grasp
    def execute_grasp(
        self, T_world_grasp: np.ndarray, object_bodies: Collection[int] | None = None
    ) -> GraspOutcome:
        """Pre-grasp, approach, close, lift and check whether an object is held.

        Args:
            T_world_grasp: (4, 4) grasp pose (fingertip midpoint, x = opening, z = approach).
            object_bodies: the bodies that count as graspable objects; None: every body other
                than the gripper touching both fingers counts.

        Returns:
            The outcome. The gripper is left where the grasp ended (call :meth:`park` or
            :meth:`reset` next); a held object is left in the fingers.
        """
        cfg, c = self.config, self.client
        T_grasp = np.asarray(T_world_grasp, dtype=np.float64)
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_grasp[:3, 2]
        self.reset(T_pre)
        blocked = self.touching()
        if blocked:
            return GraspOutcome(False, COLLISION_AT_PREGRASP, pregrasp_contacts=_ids(blocked))
        candidates = None if object_bodies is None else set(object_bodies)
        bodies = [c.getBodyUniqueId(k) for k in range(c.getNumBodies())]
        z_before = {b: c.getBasePositionAndOrientation(b)[0][2] for b in bodies if b != self.body}

        approach, fraction = self._move_linear(T_pre, T_grasp, cfg.approach_speed_m_s, True)
        steps = approach.steps
        if approach.contacts and cfg.abort_on_approach_contact:
            return GraspOutcome(
                False,
                COLLISION_DURING_APPROACH,
                approach_contacts=_ids(approach.contacts),
                approach_fraction=fraction,
                finger_gap_m=self.finger_gap_m(),
                steps=steps,
            )
        steps += self._close()
        T_now = self.T_world_grasp()
        T_lift = T_now.copy()
        T_lift[2, 3] += cfg.lift_m
        lift, _ = self._move_linear(T_now, T_lift, cfg.lift_speed_m_s, False)
        steps += lift.steps
        for _ in range(cfg.hold_steps):
            self._step()
        steps += cfg.hold_steps

        both = self._finger_contacts(self.fingers[0]) & self._finger_contacts(self.fingers[1])
        if candidates is not None:
            both &= candidates
        rises = {
            b: c.getBasePositionAndOrientation(b)[0][2] - z_before.get(b, math.inf) for b in both
        }
        raised = [b for b, dz in rises.items() if dz >= cfg.min_lift_fraction * cfg.lift_m]
        common = {
            "approach_contacts": _ids(approach.contacts),
            "approach_fraction": fraction,
            "finger_gap_m": self.finger_gap_m(),
            "steps": steps,
        }
        if raised:
            held = max(raised, key=lambda b: rises[b])
            return GraspOutcome(True, SUCCESS, held_body=int(held), **common)
        return GraspOutcome(False, NOT_LIFTED if both else NOTHING_HELD, **common)


def _ids(bodies: Collection[int]) -> tuple[int, ...]:
    return tuple(sorted(int(b) for b in bodies))


def _pose_matrix(position: np.ndarray, R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position
    return T


#: rotation matrix bytes -> quaternion: the palm keeps its orientation through a motion, and
#: scipy's conversion of the same matrix at every physics step was 15 % of a grasp's wall time
_QUATERNIONS: dict[bytes, list[float]] = {}


def _position_quat(T: np.ndarray) -> tuple[list[float], list[float]]:
    R = np.ascontiguousarray(T[:3, :3], dtype=np.float64)
    key = R.tobytes()
    quat = _QUATERNIONS.get(key)
    if quat is None:  # the same matrix gives the same quaternion: the cache changes no result
        if len(_QUATERNIONS) >= 256:
            _QUATERNIONS.clear()
        quat = _QUATERNIONS[key] = Rotation.from_matrix(R).as_quat().tolist()
    return T[:3, 3].tolist(), list(quat)
