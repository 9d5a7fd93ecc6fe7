"""Calibration of the simulated gripper: does it judge like physics?

The simulator is the judge of every planner and, through the labels, the teacher of the network,
so its gripper is checked against what physics says a parallel-jaw grasp does. One object at a
time (a box, an upright cylinder or a sphere, ``width_m`` across the jaws, of a set mass) stands
on the ground of an otherwise empty world (``sim/drop.py``'s physics: friction, solver, time
step), and :class:`SimGripper` executes one grasp on it (``measure=True``):

* **good grasps** are well-centred antipodal grasps, top-down or from the side, whose
  fingertips pass the contact line by 2-10 mm (a sphere: below its equator; 15-30 mm below a
  box's or cylinder's top, whichever is deeper), with pose noise of at most ``noise_m`` and
  ``noise_deg``; physics says they lift;
* **bad grasps** are those physics says fail: fingertips well above a sphere's equator (the
  contact normals lie outside the friction cone, and a sphere cannot turn into the jaws), jaws
  closing beside the object, and a load heavier than 2 mu F (the friction of both pads at the
  grip force F cannot carry the weight).

A trial records the outcome (success, and why not: missed, slipped during the lift, not lifted,
collision), the held squeeze and the deepest finger penetration. ``bench/sim_calibration.py``
runs the suite and writes ``outputs/bench/sim_calibration.json``; tests run a sample of it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.sim.drop import DropConfig
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.gripper import GraspOutcome, SimGripper, SimGripperConfig
from graspnet2.sim.gripper_config import at_world_timestep
from graspnet2.sim.tote_physics import _TotePhysics
from graspnet2.validation import frozen_config, spec

SHAPES = ("box", "cylinder", "sphere")
KINDS = ("good", "bad_friction_cone", "bad_beside", "bad_heavy")

#: Box depth along the jaws' normal and box / cylinder height, metres.
_BOX_LENGTH_M = 0.05
_HEIGHT_M = 0.08


@frozen_config(SimConfigError)
class CalibrationObject:
    """One test object standing on the ground (metres, kilograms).

    Attributes:
        shape: ``"box"``, ``"cylinder"`` (upright) or ``"sphere"``.
        width_m: its size across the jaws (box width, cylinder or sphere diameter).
        mass_kg: its mass.
    """

    shape: str = field(metadata=spec(choices=SHAPES))
    width_m: float = field(metadata=spec(gt=0))
    mass_kg: float = field(metadata=spec(gt=0))

    @property
    def height_m(self) -> float:
        """The object's height, metres: a sphere's diameter, else the box / cylinder height."""
        return self.width_m if self.shape == "sphere" else _HEIGHT_M

    def mesh(self) -> trimesh.Trimesh:
        """The object in its own frame: centred, its base at z = -height / 2."""
        if self.shape == "box":
            return trimesh.creation.box(extents=(self.width_m, _BOX_LENGTH_M, _HEIGHT_M))
        if self.shape == "cylinder":
            return trimesh.creation.cylinder(radius=self.width_m / 2, height=_HEIGHT_M, sections=48)
        return trimesh.creation.icosphere(subdivisions=4, radius=self.width_m / 2)


@dataclass(frozen=True)
class CalibrationGrasp:
    """A grasp of the suite: its kind and pose, and the force it is executed with.

    Attributes:
        kind: one of :data:`KINDS`.
        direction: ``"top"`` (approach -z) or ``"side"`` (approach along -y, horizontal).
        T_world_grasp: (4, 4) the pose (fingertip midpoint, x = opening, z = approach).
        force_n: the grip force F it is executed with.
    """

    kind: str
    direction: str
    T_world_grasp: np.ndarray
    force_n: float


@dataclass(frozen=True)
class CalibrationTrial:
    """One executed grasp of the suite."""

    obj: CalibrationObject
    grasp: CalibrationGrasp
    outcome: GraspOutcome

    @property
    def expected_success(self) -> bool:
        """Whether the grasp should hold the object: only the ``"good"`` kind should."""
        return self.grasp.kind == "good"

    def as_dict(self) -> dict:
        """One flat row of the suite's report: the object, the grasp and its outcome."""
        o = self.outcome
        return {
            "shape": self.obj.shape,
            "width_m": self.obj.width_m,
            "mass_kg": self.obj.mass_kg,
            "kind": self.grasp.kind,
            "direction": self.grasp.direction,
            "force_n": self.grasp.force_n,
            "success": o.success,
            "reason": o.reason,
            "squeeze_n": o.squeeze_n,
            "penetration_m": o.penetration_m,
        }


@dataclass(frozen=True)
class CalibrationConfig:
    """The physics and the grasp noise of the suite.

    Attributes:
        drop: the world's physics (friction mu of objects and ground, solver, time step).
        gripper: the simulated gripper (pads, speeds, force); ``finger_force_n`` is set per
            grasp.
        noise_m: pose noise of good grasps, uniform in a ball of this radius, metres.
        noise_deg: and a rotation about a random axis up to this angle.
        force_n: grip force F of the good and geometric bad grasps.
    """

    drop: DropConfig = field(default_factory=DropConfig)
    gripper: SimGripperConfig = field(default_factory=SimGripperConfig)
    noise_m: float = 0.002
    noise_deg: float = 3.0
    force_n: float = 40.0

    @property
    def friction(self) -> float:
        """The pads' effective Coulomb coefficient: pybullet multiplies the two bodies'."""
        return self.gripper.finger_lateral_friction * self.drop.lateral_friction


def _grasp_pose(origin: np.ndarray, direction: str) -> np.ndarray:
    """Grasp pose: x = the jaws' axis (world x), z = the approach, down (top) or -y (side)."""
    T = np.eye(4)
    if direction == "top":
        T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    else:  # approach along -y: z = (0, -1, 0), x = (1, 0, 0), y = z x x = (0, 0, 1)
        T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    T[:3, 3] = origin
    return T


def _noisy(T: np.ndarray, rng: np.random.Generator, noise_m: float, noise_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = math.radians(noise_deg) * rng.uniform(-1.0, 1.0)
    offset = rng.normal(size=3)
    offset *= noise_m * rng.uniform() ** (1 / 3) / np.linalg.norm(offset)
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(angle * axis).as_matrix() @ T[:3, :3]
    out[:3, 3] += offset
    return out


def side_grasp_height(
    obj: CalibrationObject, spec: GripperSpec, config: CalibrationConfig
) -> float:
    """Height of a side grasp: half the object's, or higher where the palm (its width spans
    the grasp height) would touch the ground, with 5 mm to spare beyond the pose noise (the
    offset and the tilt over the fingers and palm).

    Raises:
        SimConfigError: a sphere would then be held above its friction cone (more than 0.3 of
            its radius above the equator): only top grasps are physical.
    """
    reach = spec.finger_length_m + spec.palm_thickness_m
    spare = 0.005 + config.noise_m + math.sin(math.radians(config.noise_deg)) * reach
    height = max(obj.height_m / 2, spec.palm_width_m / 2 + spare)
    if obj.shape == "sphere" and height - obj.height_m / 2 > 0.3 * obj.height_m / 2:
        raise SimConfigError(
            f"a side grasp of a {obj.width_m * 1e3:.0f} mm sphere on the ground touches it "
            "above the friction cone (the palm keeps the jaws too high): use top grasps"
        )
    return height


def good_grasp(
    obj: CalibrationObject,
    direction: str,
    rng: np.random.Generator,
    config: CalibrationConfig,
    spec: GripperSpec | None = None,
) -> CalibrationGrasp:
    """A well-centred antipodal grasp (module docstring) with pose noise.

    Top-down: the fingertips 15-30 mm below a box's or cylinder's top, or 2-10 mm below a
    sphere's equator. From the side (approach along -y, at :func:`side_grasp_height`): the
    fingertips 15-30 mm past a box's near face (at most its depth less 5 mm), 2-10 mm past a
    cylinder's or sphere's axis.
    """
    spec = spec or GripperSpec()
    h = obj.height_m
    if direction == "top":
        if obj.shape == "sphere":
            depth = h / 2 + rng.uniform(0.002, 0.010)
        else:
            depth = rng.uniform(0.015, 0.030)
        origin = np.array([0.0, 0.0, h - depth])
    else:
        near = _BOX_LENGTH_M / 2 if obj.shape == "box" else obj.width_m / 2
        if obj.shape == "box":
            past = min(rng.uniform(0.015, 0.030), 2 * near - 0.005)
        else:  # a round flank: the pads must reach past the axis to close across it
            past = near + rng.uniform(0.002, 0.010)
        height = side_grasp_height(obj, spec, config)
        origin = np.array([0.0, near - past, height])
    T = _noisy(_grasp_pose(origin, direction), rng, config.noise_m, config.noise_deg)
    return CalibrationGrasp("good", direction, T, config.force_n)


def bad_grasp(
    obj: CalibrationObject, kind: str, rng: np.random.Generator, config: CalibrationConfig
) -> CalibrationGrasp:
    """A grasp physics says fails (module docstring), top-down.

    * ``bad_friction_cone`` (spheres): fingertips at 10-40 % of the radius below the top, so
      the pads touch the sphere where its normal is 37-64 deg from the jaws' axis, beyond the
      friction cone of mu (27 deg at 0.5);
    * ``bad_beside``: the jaws' centre 5-15 mm beyond the object's edge along the jaws'
      normal (y), so they close in the air beside it;
    * ``bad_heavy``: a good grasp at a grip force F with 2 mu F = 0.25-0.5 of the weight.
    """
    h = obj.height_m
    if kind == "bad_friction_cone":
        if obj.shape != "sphere":
            raise SimConfigError("bad_friction_cone grasps are defined on spheres")
        origin = np.array([0.0, 0.0, h - rng.uniform(0.1, 0.4) * h / 2])
        return CalibrationGrasp(kind, "top", _grasp_pose(origin, "top"), config.force_n)
    if kind == "bad_beside":
        half = (_BOX_LENGTH_M if obj.shape == "box" else obj.width_m) / 2
        finger_half = GripperSpec().finger_width_m / 2
        offset = half + finger_half + rng.uniform(0.005, 0.015)
        depth = min(rng.uniform(0.015, 0.030), 0.8 * h)
        origin = np.array([0.0, offset * rng.choice([-1.0, 1.0]), h - depth])
        return CalibrationGrasp(kind, "top", _grasp_pose(origin, "top"), config.force_n)
    if kind == "bad_heavy":
        weight = obj.mass_kg * 9.81
        force = rng.uniform(0.25, 0.5) * weight / (2 * config.friction)
        good = good_grasp(obj, "top", rng, config)
        return dataclasses.replace(good, kind=kind, force_n=float(force))
    raise SimConfigError(f"unknown bad grasp kind {kind!r}; valid: {KINDS[1:]}")


def run_trial(
    obj: CalibrationObject,
    grasp: CalibrationGrasp,
    spec: GripperSpec,
    config: CalibrationConfig,
) -> CalibrationTrial:
    """Execute one grasp on the object standing alone on the ground (module docstring)."""
    mesh = obj.mesh()
    # the mass through the density, so that the inertia is the object's too
    drop = dataclasses.replace(config.drop, density_kg_m3=obj.mass_kg / float(mesh.volume))
    phys = _TotePhysics(drop)
    try:
        phys.remove_walls()
        T = np.eye(4)
        T[2, 3] = obj.height_m / 2
        phys.add(ObjectMesh(name=f"{obj.shape}_{obj.width_m * 1e3:.0f}mm", mesh=mesh), T)
        body = phys.bodies[0]
        phys.settle(120)
        gripper_config = dataclasses.replace(
            at_world_timestep(config.gripper, config.drop.timestep_s), finger_force_n=grasp.force_n
        )
        gripper = SimGripper(phys.client, spec, gripper_config)
        outcome = gripper.execute_grasp(grasp.T_world_grasp, {body}, measure=True)
    finally:
        phys.close()
    return CalibrationTrial(obj, grasp, outcome)
