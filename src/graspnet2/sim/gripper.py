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
The fingers close under position control at ``finger_speed_m_s`` (force-limited) until both
touch, then the leading finger switches to force control and presses with ``finger_force_n``
(the gripper's ``max_grip_force_n`` unless set): the held squeeze is that force, as with a real
gripper's grasp command, whatever the closing speed. The pads' contacts are compliant
(``pad_contact_stiffness_n_m``). ``bench/sim_calibration.py`` measures it all.

All lengths are metres, times seconds, forces newtons.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection
from typing import Any

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.sim.gripper_config import (
    COLLISION_AT_PREGRASP,
    COLLISION_DURING_APPROACH,
    MISSED,
    NOT_LIFTED,
    NOTHING_HELD,
    SLIPPED,
    SUCCESS,
    GraspOutcome,
    SimGripperConfig,
)
from graspnet2.sim.gripper_parts import (
    Attempt,
    Measurement,
    Motion,
    body_heights,
    body_ids,
    load_gripper_body,
    locate_touch,
    measured,
    pose_matrix,
    position_quat,
)

__all__ = [
    "COLLISION_AT_PREGRASP",
    "COLLISION_DURING_APPROACH",
    "MISSED",
    "NOTHING_HELD",
    "NOT_LIFTED",
    "SLIPPED",
    "SUCCESS",
    "GraspOutcome",
    "SimGripper",
    "SimGripperConfig",
]

log = logging.getLogger(__name__)

#: A finger contact is on its pad when the normal is within 60 deg of the closing axis.
_PAD_NORMAL_COS = 0.5
#: The gear constraint's force limit, as a multiple of the grip force (it carries the neg
#: finger's share of closing and corrects asymmetries; it never needs to hold the squeeze).
_GEAR_FORCE_FACTOR = 3.0
#: Where the gripper waits between grasps: far from the tote, in the air (it is never rendered).
_PARK_POSITION_M = (2.0, 2.0, 1.0)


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
        park = pose_matrix(np.array(_PARK_POSITION_M), np.eye(3))
        self.body = load_gripper_body(client, spec, park)
        self.fingers = self._finger_joints()
        self._set_finger_dynamics()
        self._squeeze_n: float | None = None
        self._ramp = 0.0
        self._substeps = 1
        self._measurement: Measurement | None = None
        self.gear = self._create_gear()
        # pybullet poses a base by its inertial frame: keep the grasp -> inertial offset.
        info = client.getDynamicsInfo(self.body, -1)
        self.T_grasp_com = pose_matrix(np.array(info[3]), Rotation.from_quat(info[4]).as_matrix())
        self.T_com_grasp = np.linalg.inv(self.T_grasp_com)
        self.constraint = client.createConstraint(
            self.body, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 0]
        )
        self.reset(park)

    def _finger_joints(self) -> tuple[int, int]:
        """(pos, neg) joint indices of the fingers in the loaded body."""
        client = self.client
        joints = {
            client.getJointInfo(self.body, j)[1].decode(): j
            for j in range(client.getNumJoints(self.body))
        }
        return (joints["finger_pos_joint"], joints["finger_neg_joint"])

    def _set_finger_dynamics(self) -> None:
        """Friction of palm and fingers, the fingers' friction anchors and pad stiffness."""
        client = self.client
        for link in (-1, *self.fingers):
            client.changeDynamics(
                self.body, link, lateralFriction=self.config.finger_lateral_friction
            )
        for link in self.fingers:
            # Bullet's friction anchors keep a contact's friction point fixed on both bodies
            # between steps: without them a 500 g sphere slid out of 40 N pads at the finer
            # steps a 5 g object needs (0 of 6 held at 8 substeps, all with anchors)
            client.changeDynamics(self.body, link, frictionAnchor=1)
        if self.config.pad_contact_stiffness_n_m is not None:
            for link in self.fingers:
                client.changeDynamics(
                    self.body,
                    link,
                    contactStiffness=self.config.pad_contact_stiffness_n_m,
                    contactDamping=self.config.pad_contact_damping_n_s_m,
                )

    def _create_gear(self) -> int:
        """The gear constraint between the fingers (its id), the neg finger's motor off."""
        client = self.client
        # the fingers' linkage: q_neg = q_pos (Bullet's gear: q_a + ratio q_b = 0), its motor off
        gear = client.createConstraint(
            self.body,
            self.fingers[0],
            self.body,
            self.fingers[1],
            pybullet.JOINT_GEAR,
            [1, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
        )
        client.changeConstraint(gear, gearRatio=-1.0, maxForce=_GEAR_FORCE_FACTOR * self.force_n)
        client.setJointMotorControl2(
            self.body, self.fingers[1], pybullet.VELOCITY_CONTROL, force=0.0
        )
        return gear

    # ----------------------------------------------------------------- state
    def T_world_grasp(self) -> np.ndarray:
        """(4, 4) current pose of the grasp frame (the gripper's base link frame)."""
        position, quat = self.client.getBasePositionAndOrientation(self.body)
        T_world_com = pose_matrix(np.array(position), Rotation.from_quat(quat).as_matrix())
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
        position, quat = position_quat(T_world_com)
        c.resetBasePositionAndOrientation(self.body, position, quat)
        c.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for j in self.fingers:
            c.resetJointState(self.body, j, 0.0, 0.0)
        self._hold(T_world_grasp)
        self._drive_fingers(0.0)

    def park(self) -> None:
        """Move the gripper out of the way (between grasps)."""
        self.reset(pose_matrix(np.array(_PARK_POSITION_M), np.eye(3)))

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

    def _finger_contacts(self, finger: int, pads_only: bool = False) -> set[int]:
        """Bodies touching a finger; ``pads_only``: on its inner pad (the contact normal
        within 60 deg of the closing axis), not its tip or back.
        """
        tol = self.config.contact_tolerance_m
        points = self.client.getContactPoints(bodyA=self.body, linkIndexA=finger)
        axis = self.T_world_grasp()[:3, 0] if pads_only else None
        return {
            p[2]
            for p in points
            if p[8] <= tol
            and p[2] != self.body
            and (axis is None or abs(float(np.dot(p[7], axis))) >= _PAD_NORMAL_COS)
        }

    def _contacts(self) -> list[Any]:
        """The gripper's contact points with other bodies (pybullet rows), within tolerance."""
        tol = self.config.contact_tolerance_m
        points = self.client.getContactPoints(bodyA=self.body)
        return [p for p in points if p[8] <= tol and p[2] != self.body]

    # ----------------------------------------------------------------- motion
    def _hold(self, T_world_grasp: np.ndarray) -> None:
        T_world_com = np.asarray(T_world_grasp, dtype=np.float64) @ self.T_grasp_com
        position, quat = position_quat(T_world_com)
        self.client.changeConstraint(
            self.constraint,
            jointChildPivot=position,
            jointChildFrameOrientation=quat,
            maxForce=self.config.constraint_max_force_n,
        )

    def _drive_fingers(self, target: float) -> None:
        """Drive the "pos" finger to ``target`` at ``finger_speed_m_s`` with the force limit;
        the gear constraint (:meth:`__init__`) moves the "neg" finger alike.

        A real parallel gripper's linkage keeps the fingers centred. Two independent
        force-limited fingers fight over an object instead, and the sequential solver lets one
        win and push the object sideways (seen: 12 mm off-centre at 40 N). A position servo of
        the neg finger on the pos finger's position, used before, kept them together while
        both were position-controlled but oscillated against a force-controlled pos finger on
        light objects (a 5 g box was squeezed out); the gear is one constraint the solver
        solves with the contacts.
        """
        self._finger_target = float(target)
        self._squeeze_n = None
        self.client.setJointMotorControl2(
            self.body,
            self.fingers[0],
            pybullet.POSITION_CONTROL,
            targetPosition=self._finger_target,
            force=self.force_n,
            maxVelocity=self.config.finger_speed_m_s,
        )

    def _step(self) -> None:
        """One physics step of ``timestep_s``: ``_substeps`` world steps (see :attr:`substeps`)."""
        if self._squeeze_n is not None:
            self._ramp = min(1.0, self._ramp + 1.0 / max(1, self.config.squeeze_ramp_steps))
        for _ in range(self._substeps):
            if self._squeeze_n is not None:  # a joint force lasts one world step: apply again
                for finger in self.fingers:
                    self.client.setJointMotorControl2(
                        self.body,
                        finger,
                        pybullet.TORQUE_CONTROL,
                        force=self._ramp * self._squeeze_n,
                    )
            self.client.stepSimulation()
        if self._measurement is not None:
            self._sample(self._measurement)

    def _sample(self, m: Measurement) -> None:
        points = self.client.getContactPoints(bodyA=self.body)
        fingers = set(self.fingers)
        objects = m.objects
        depths = [
            -p[8]
            for p in points
            if p[3] in fingers and p[2] != self.body and (objects is None or p[2] in objects)
        ]
        m.deepest_m = max([m.deepest_m, *depths])
        if m.holding and m.body is not None:
            force = [
                sum(p[9] for p in points if p[3] == f and p[2] == m.body) for f in self.fingers
            ]
            m.held_forces.append((force[0], force[1]))

    def _squeeze(self) -> None:
        """From position to force control: each finger presses with the set force (the gear
        keeps them symmetric), so the squeeze no longer depends on how the
        position motor's velocity target meets the contact's stiffness (measured: 2.2 N at
        0.01 m/s and 22.6 N at 0.1 m/s whatever the set force).
        """
        self.client.setJointMotorControl2(  # its motor off: the joint forces alone act
            self.body, self.fingers[0], pybullet.VELOCITY_CONTROL, force=0.0
        )
        # ramped up over squeeze_ramp_steps, as a gripper's force controller does: a step to
        # the full force drove a 5 g object through the pads
        self._squeeze_n = float(self.force_n)
        self._ramp = 0.0

    def _move_linear(
        self, T_start: np.ndarray, T_goal: np.ndarray, speed: float, stop_on_contact: bool
    ) -> tuple[Motion, float]:
        """Drive the palm along the straight line from T_start to T_goal (same orientation).

        Returns:
            The motion's steps and contacts, and the fraction of the path commanded.
        """
        motion = Motion()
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
                    motion.contacts |= {p[2] for p in touching}
                    locate_touch(motion, T_goal, touching, self.fingers)
                    # stop where it is: no more pushing into what it touched
                    self._hold(self.T_world_grasp())
                    return motion, k / n
        return motion, 1.0

    def _close(self) -> int:
        """Close the fingers at ``finger_speed_m_s`` until both touch something (or they stop,
        or ``close_max_steps``), then squeeze with the set force for ``squeeze_steps``;
        returns the steps.
        """
        self._drive_fingers(self.travel_m)
        still, steps, last = 0, 0, self.finger_positions()
        for steps in range(1, self.close_step_limit() + 1):  # noqa: B007
            self._step()
            if self._finger_contacts(self.fingers[0]) and self._finger_contacts(self.fingers[1]):
                break
            if steps % 4:
                continue
            now = self.finger_positions()
            moved = float(np.abs(now - last).max())
            last = now
            still = still + 1 if moved < 1e-5 else 0
            if still >= 3:
                break
        self._squeeze()
        for _ in range(self.config.squeeze_steps):
            self._step()
        return steps + self.config.squeeze_steps

    def close_step_limit(self) -> int:
        """Steps closing may take: ``close_max_steps``, or the full travel at the finger speed
        plus a quarter where that takes longer (``SimGripperConfig.close_max_steps``).
        """
        cfg = self.config
        travel_steps = 1.25 * self.travel_m / (cfg.finger_speed_m_s * cfg.timestep_s)
        return max(cfg.close_max_steps, math.ceil(travel_steps))

    def _between_fingers(self, candidates: set[int] | None, pads_only: bool = False) -> set[int]:
        both = self._finger_contacts(self.fingers[0], pads_only) & self._finger_contacts(
            self.fingers[1], pads_only
        )
        return both if candidates is None else both & candidates

    # ----------------------------------------------------------------- the grasp
    def execute_grasp(
        self,
        T_world_grasp: np.ndarray,
        object_bodies: Collection[int] | None = None,
        measure: bool = False,
    ) -> GraspOutcome:
        """Pre-grasp, approach, close, lift and check whether an object is held.

        Args:
            T_world_grasp: (4, 4) grasp pose (fingertip midpoint, x = opening, z = approach).
            object_bodies: the bodies that count as graspable objects; None: every body other
                than the gripper touching both fingers counts.
            measure: also measure the held squeeze and the fingers' deepest penetration
                (``GraspOutcome.squeeze_n``, ``penetration_m``; a contact query per step).

        Returns:
            The outcome. The gripper is left where the grasp ended (call :meth:`park` or
            :meth:`reset` next); a held object is left in the fingers.
        """
        cfg = self.config
        T_grasp = np.asarray(T_world_grasp, dtype=np.float64)
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_grasp[:3, 2]
        self.reset(T_pre)
        blocked = self.touching()
        if blocked:
            return GraspOutcome(False, COLLISION_AT_PREGRASP, pregrasp_contacts=body_ids(blocked))
        candidates = None if object_bodies is None else set(object_bodies)
        z_before = body_heights(self.client, self.body)

        approach, fraction = self._move_linear(T_pre, T_grasp, cfg.approach_speed_m_s, True)
        steps = approach.steps
        if approach.contacts and cfg.abort_on_approach_contact:
            return GraspOutcome(
                False,
                COLLISION_DURING_APPROACH,
                approach_contacts=body_ids(approach.contacts),
                approach_touch_part=approach.touch_part,
                approach_touch_above_tips_m=approach.touch_above_tips_m,
                approach_fraction=fraction,
                finger_gap_m=self.finger_gap_m(),
                steps=steps,
            )
        measurement = self._measurement = Measurement(candidates) if measure else None
        grasped, closed_steps = self._close_lift_and_hold(candidates, measurement)
        steps += closed_steps
        return self._judge_lift(
            Attempt(candidates, grasped, z_before, approach, fraction, steps, measurement)
        )

    def _close_lift_and_hold(
        self, candidates: set[int] | None, measurement: Measurement | None
    ) -> tuple[set[int], int]:
        """(bodies between the pads once closed, steps) of closing, lifting and holding."""
        cfg, c = self.config, self.client
        # finer world steps from closing to the end of the hold (Bullet's own substeps would
        # apply a joint force in the first of them only)
        c.setPhysicsEngineParameter(fixedTimeStep=cfg.timestep_s / cfg.substeps)
        self._substeps = cfg.substeps
        try:
            steps = self._close()
            grasped = self._between_fingers(candidates, pads_only=True)
            T_now = self.T_world_grasp()
            T_lift = T_now.copy()
            T_lift[2, 3] += cfg.lift_m
            lift, _ = self._move_linear(T_now, T_lift, cfg.lift_speed_m_s, False)
            steps += lift.steps
            if measurement is not None:
                measurement.holding, measurement.body = True, min(grasped, default=None)
            for _ in range(cfg.hold_steps):
                self._step()
            steps += cfg.hold_steps
        finally:
            self._measurement = None
            c.setPhysicsEngineParameter(fixedTimeStep=cfg.timestep_s)
            self._substeps = 1
        return grasped, steps

    def _judge_lift(self, attempt: Attempt) -> GraspOutcome:
        """The outcome after the hold: held if an object between the fingers rose with them."""
        cfg, c = self.config, self.client
        grasped = attempt.grasped
        both = self._between_fingers(attempt.candidates)
        rises = {
            b: c.getBasePositionAndOrientation(b)[0][2] - attempt.z_before.get(b, math.inf)
            for b in both
        }
        raised = [b for b, dz in rises.items() if dz >= cfg.min_lift_fraction * cfg.lift_m]
        held = int(max(raised, key=lambda b: rises[b])) if raised else None
        if held is not None:
            reason = SUCCESS
        else:
            reason = NOT_LIFTED if both else SLIPPED if grasped else MISSED
        squeeze_n, penetration_m = measured(attempt.measurement)
        return GraspOutcome(
            held is not None,
            reason,
            held_body=held,
            approach_contacts=body_ids(attempt.approach.contacts),
            approach_touch_part=attempt.approach.touch_part,
            approach_touch_above_tips_m=attempt.approach.touch_above_tips_m,
            approach_fraction=attempt.fraction,
            finger_gap_m=self.finger_gap_m(),
            steps=attempt.steps,
            grasped_body=min(grasped) if grasped else None,
            squeeze_n=squeeze_n,
            penetration_m=penetration_m,
        )
