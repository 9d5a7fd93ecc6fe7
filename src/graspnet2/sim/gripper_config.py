"""The simulated gripper's settings and what one executed grasp did (``sim/gripper.py``).

All lengths are metres, times seconds, forces newtons.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from graspnet2.sim.errors import SimConfigError
from graspnet2.validation import checked, frozen_config

#: Outcome reasons of :meth:`SimGripper.execute_grasp`.
SUCCESS = "success"
COLLISION_AT_PREGRASP = "collision at pre-grasp"
COLLISION_DURING_APPROACH = "collision during approach"
#: No object was between both fingers when they had closed (the grasp closed beside or above it).
MISSED = "missed"
#: An object was between both fingers when they had closed, and none after the lift.
SLIPPED = "slipped during the lift"
#: An object is still between both fingers after the lift but did not rise with them.
NOT_LIFTED = "object not lifted"
#: The former name of :data:`MISSED` (before the outcome told a miss from a slip).
NOTHING_HELD = MISSED

#: The gripper's default physics step (the default ``DropConfig.timestep_s`` too), seconds.
DEFAULT_TIMESTEP_S = 1.0 / 240.0


@frozen_config(SimConfigError, prefix="gripper ", coerce=True)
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
            no longer move), but never fewer than the full travel takes at
            ``finger_speed_m_s`` (plus a quarter): a cap that stopped slow fingers short of
            the object switched to force control in mid-air, and the ramping force then drove
            them into it (measured: 1.38 mm into a 5 g box at 0.01 m/s, docs/simulation.md).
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
        squeeze_steps: steps of force control after both fingers touch, before the lift:
            the fingers press with ``finger_force_n`` each (a real gripper's grasp command:
            move at a speed until contact, then hold a force), so the held squeeze is the set
            force at any closing speed (docs/simulation.md, "The simulated gripper").
        pad_contact_stiffness_n_m: stiffness of the finger pads' contacts (Bullet's
            ``contactStiffness``): compliant rubber-like pads, which also keep the solver from
            driving a light object into the fingers; None: Bullet's rigid contacts.
        pad_contact_damping_n_s_m: damping of those contacts (``contactDamping``).
        substeps: world steps of ``timestep_s / substeps`` per physics step from closing to
            the end of the hold (``timestep_s`` elsewhere): a 5 g object squeezed at 40 N
            needs them. On 48 noisy grasps of 5 g boxes, cylinders and spheres: at 240 Hz
            alone 14 were pushed out of the pads; with 4 substeps none, but the pads sank up
            to 2.1 mm; with 6, 0.54 mm; with 8, 0.30 mm (a trial then costs 0.6 s instead of
            0.14 s). Substeps only while closing, not during the lift, let 1-7 of 48 slip.
    """

    finger_force_n: float | None = checked(None, gt=0, unit="N")
    pregrasp_distance_m: float = checked(0.07, gt=0)
    approach_speed_m_s: float = checked(0.1, gt=0)
    lift_m: float = checked(0.1, gt=0)
    lift_speed_m_s: float = checked(0.1, gt=0)
    finger_speed_m_s: float = checked(0.04, gt=0)
    close_max_steps: int = checked(300, ge=0)
    hold_steps: int = checked(24, ge=0)
    min_lift_fraction: float = checked(0.5, gt=0, le=1)
    contact_tolerance_m: float = checked(0.001, ge=0)
    abort_on_approach_contact: bool = False
    constraint_max_force_n: float = checked(300.0, gt=0)
    finger_lateral_friction: float = checked(1.0, ge=0)
    timestep_s: float = checked(DEFAULT_TIMESTEP_S, gt=0, le=0.05, unit="s")
    squeeze_steps: int = checked(60, ge=0)
    squeeze_ramp_steps: int = checked(30, ge=1)
    substeps: int = checked(8, ge=1)
    pad_contact_stiffness_n_m: float | None = checked(3.0e5, gt=0)
    pad_contact_damping_n_s_m: float = checked(300.0, ge=0)


@dataclass(frozen=True)
class GraspOutcome:
    """What one executed grasp did.

    Attributes:
        success: an object was held after the lift.
        reason: :data:`SUCCESS`, :data:`COLLISION_AT_PREGRASP`, :data:`COLLISION_DURING_APPROACH`,
            :data:`MISSED`, :data:`SLIPPED` or :data:`NOT_LIFTED`.
        held_body: pybullet body id of the held object (None unless ``success``).
        held_object: index of the held object in the caller's object list (filled in by the
            world that knows the mapping, e.g. ``ClutterWorld``; None otherwise).
        pregrasp_contacts: body ids touching the gripper at the pre-grasp pose.
        approach_contacts: body ids the gripper touched during the approach (it stopped there).
        approach_objects: the same contacts as indices in the caller's object list, -1 for a
            body that is no object (the ground); filled in by the world that knows the mapping
            (``ClutterWorld``), empty otherwise.
        approach_touch_part: the gripper part, ``"finger"`` or ``"palm"``, of the approach
            contact nearest the planned fingertips (None: the approach touched nothing).
        approach_touch_above_tips_m: that contact's height above the planned fingertips
            along the approach, metres (about d where a finger met the surface at the grasp
            point's level; NaN: nothing touched).
        approach_fraction: how much of the approach was travelled, in [0, 1].
        finger_gap_m: distance between the inner finger faces at the end of the lift.
        steps: physics steps simulated.
        grasped_body: the object between both fingers when they had closed (None: a miss).
        squeeze_n: with ``measure=True``: the mean normal force between each finger and the
            grasped object over the hold at the top of the lift (the smaller finger's), N;
            NaN when not measured or nothing was grasped.
        penetration_m: with ``measure=True``: the deepest any finger sank into any object
            from the start of closing to the end of the hold (>= 0), metres; NaN otherwise.
    """

    success: bool
    reason: str
    held_body: int | None = None
    held_object: int | None = None
    pregrasp_contacts: tuple[int, ...] = ()
    approach_contacts: tuple[int, ...] = ()
    approach_objects: tuple[int, ...] = ()
    approach_touch_part: str | None = None
    approach_touch_above_tips_m: float = float("nan")
    approach_fraction: float = 0.0
    finger_gap_m: float = float("nan")
    steps: int = 0
    grasped_body: int | None = None
    squeeze_n: float = float("nan")
    penetration_m: float = float("nan")

    def to_dict(self) -> dict:
        """The JSON form of the outcome (contact tuples as lists)."""
        return {
            "success": self.success,
            "reason": self.reason,
            "held_body": self.held_body,
            "held_object": self.held_object,
            "pregrasp_contacts": list(self.pregrasp_contacts),
            "approach_contacts": list(self.approach_contacts),
            "approach_objects": list(self.approach_objects),
            "approach_touch_part": self.approach_touch_part,
            "approach_touch_above_tips_m": self.approach_touch_above_tips_m,
            "approach_fraction": self.approach_fraction,
            "finger_gap_m": self.finger_gap_m,
            "steps": self.steps,
            "grasped_body": self.grasped_body,
            "squeeze_n": self.squeeze_n,
            "penetration_m": self.penetration_m,
        }


def at_world_timestep(
    gripper: SimGripperConfig, world_timestep_s: float, where: str = ""
) -> SimGripperConfig:
    """``gripper`` at the physics step of the world it runs in (``drop.timestep_s``).

    A world steps its physics at one rate, so the gripper's own ``timestep_s`` is replaced by
    the world's. A value set to neither its default nor the world's would be dropped without a
    word (a user who meant to change the physics step changed nothing), so it is a
    SimConfigError naming the key to set instead. ``where`` prefixes the keys (``"world."``).
    """
    own = gripper.timestep_s
    if not any(math.isclose(own, t, rel_tol=1e-9) for t in (DEFAULT_TIMESTEP_S, world_timestep_s)):
        raise SimConfigError(
            f"{where}gripper.timestep_s={own:g} s is not used: the gripper runs at the world's "
            f"physics step, {where}drop.timestep_s={world_timestep_s:g} s; set that instead "
            f"(or leave gripper.timestep_s at its default {DEFAULT_TIMESTEP_S:g})"
        )
    return dataclasses.replace(gripper, timestep_s=world_timestep_s)
