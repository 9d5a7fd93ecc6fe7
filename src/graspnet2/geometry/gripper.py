"""Parallel-jaw gripper specification and the box geometry derived from it.

Grasp frame convention (used everywhere in graspnet2, see ``geometry/grasp.py``):

* origin: the midpoint between the two fingertips,
* +x: the opening (closing) axis ``r``; the fingers sit at x = +-opening/2,
* +z: the approach direction, i.e. ``-n`` where ``n`` is the outward surface normal at the
  grasp point; the fingers extend from z = 0 (tips) back to z = -finger_length,
* +y = z x x (the finger-width direction).

The palm is a box behind the fingers (z in [-finger_length - palm_thickness, -finger_length]).
All lengths are metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.exceptions import GripperSpecError
from graspnet2.plain import build
from graspnet2.validation import checked, frozen_config


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in its own frame, placed by ``T_grasp_box``.

    Attributes:
        name: "finger_pos", "finger_neg" or "palm".
        extents_m: (3,) full side lengths in metres.
        T_grasp_box: (4, 4) pose of the box centre in the grasp frame.
    """

    name: str
    extents_m: np.ndarray
    T_grasp_box: np.ndarray

    @property
    def center_grasp(self) -> np.ndarray:
        """(3,) box centre in the grasp frame, metres."""
        return self.T_grasp_box[:3, 3]

    def bounds_grasp(self) -> np.ndarray:
        """(2, 3) [min, max] corners in the grasp frame (boxes are axis-aligned there)."""
        half = 0.5 * self.extents_m
        return np.stack([self.center_grasp - half, self.center_grasp + half])


def _translation(xyz: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


@frozen_config(GripperSpecError, prefix="gripper '{self.name}': ")
class GripperSpec:
    """A parallel-jaw gripper made of two box fingers and a box palm (metres).

    Attributes:
        name: human-readable identifier.
        max_opening_m: largest distance between the inner finger faces.
        finger_length_m: finger extent along the approach axis (tip to palm).
        finger_width_m: finger extent along y (the pad width).
        finger_thickness_m: finger extent along the opening axis x.
        palm_thickness_m: palm extent along the approach axis.
        palm_width_m: palm extent along y.
        palm_length_m: palm extent along x; ``None`` means max_opening + 2 finger thickness.
        max_grip_force_n: closing force limit used by the simulated gripper.
    """

    name: str = "paper_lowcost_60mm"
    # a parallel-jaw gripper larger than half a metre is almost surely millimetres
    max_opening_m: float = checked(0.060, gt=0, implausible_above=0.5)
    finger_length_m: float = checked(0.045, gt=0, implausible_above=0.5)
    finger_width_m: float = checked(0.020, gt=0, implausible_above=0.5)
    finger_thickness_m: float = checked(0.008, gt=0, implausible_above=0.5)
    palm_thickness_m: float = checked(0.020, gt=0, implausible_above=0.5)
    palm_width_m: float = checked(0.030, gt=0, implausible_above=0.5)
    palm_length_m: float | None = checked(None, gt=0, implausible_above=0.5)
    max_grip_force_n: float = checked(40.0, gt=0)

    def __post_init__(self) -> None:
        if self.palm_length_m is not None and self.palm_length_m < self.outer_width_m:
            raise GripperSpecError(
                f"gripper '{self.name}': palm_length_m={self.palm_length_m} is shorter than "
                f"the open fingers' outer width {self.outer_width_m:.4f} m"
            )

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_plain(cls, values: dict[str, Any]) -> GripperSpec:
        """Build from a plain mapping (a YAML file's, a grasp database's record), rejecting
        unknown keys (:func:`graspnet2.plain.build`).
        """
        return build(cls, values, "gripper", GripperSpecError)

    @classmethod
    def from_yaml(cls, path: str | Path) -> GripperSpec:
        """Load a spec from a YAML file such as ``conf/gripper/franka_panda.yaml``."""
        import yaml

        data = yaml.safe_load(Path(path).read_text())
        return cls.from_plain(data)

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form of the spec (JSON, checkpoints, cache configs)."""
        return asdict(self)

    # ----------------------------------------------------------------- geometry
    @property
    def outer_width_m(self) -> float:
        """Outer distance across both open fingers along x."""
        return self.max_opening_m + 2.0 * self.finger_thickness_m

    @property
    def palm_extent_x_m(self) -> float:
        """The palm's extent along x, metres: ``palm_length_m``, else the open fingers' width."""
        return self.palm_length_m if self.palm_length_m is not None else self.outer_width_m

    def boxes(self, opening_m: float | None = None) -> list[Box]:
        """The gripper as three boxes in the grasp frame.

        Args:
            opening_m: distance between the inner finger faces; defaults to the maximum.

        Returns:
            [finger_pos, finger_neg, palm] boxes.
        """
        w = self.max_opening_m if opening_m is None else float(opening_m)
        if not 0.0 <= w <= self.max_opening_m + 1e-12:
            raise GripperSpecError(
                f"opening {w} m outside [0, {self.max_opening_m}] for gripper '{self.name}'"
            )
        t, L = self.finger_thickness_m, self.finger_length_m
        finger_extents = np.array([t, self.finger_width_m, L])
        x_finger = 0.5 * w + 0.5 * t
        palm_extents = np.array([self.palm_extent_x_m, self.palm_width_m, self.palm_thickness_m])
        return [
            Box("finger_pos", finger_extents, _translation((x_finger, 0.0, -0.5 * L))),
            Box("finger_neg", finger_extents.copy(), _translation((-x_finger, 0.0, -0.5 * L))),
            Box("palm", palm_extents, _translation((0.0, 0.0, -L - 0.5 * self.palm_thickness_m))),
        ]

    def to_urdf(self, finger_mass_kg: float = 0.02, palm_mass_kg: float = 0.3) -> str:
        """A URDF of the gripper for PyBullet: palm base link, two prismatic fingers.

        The base link frame is the grasp frame at full opening. Each finger joint's position
        q in [0, max_opening/2] is how far that finger has closed towards the centre.
        """

        def box_xml(box: Box, origin: np.ndarray) -> str:
            sx, sy, sz = box.extents_m
            ox, oy, oz = origin
            geom = f'<geometry><box size="{sx:.6f} {sy:.6f} {sz:.6f}"/></geometry>'
            org = f'<origin xyz="{ox:.6f} {oy:.6f} {oz:.6f}" rpy="0 0 0"/>'
            return f"<visual>{org}{geom}</visual><collision>{org}{geom}</collision>"

        def inertial(mass: float, extents: np.ndarray, origin: np.ndarray) -> str:
            sx, sy, sz = extents
            ixx = mass * (sy**2 + sz**2) / 12.0
            iyy = mass * (sx**2 + sz**2) / 12.0
            izz = mass * (sx**2 + sy**2) / 12.0
            ox, oy, oz = origin
            return (
                f'<inertial><origin xyz="{ox:.6f} {oy:.6f} {oz:.6f}"/><mass value="{mass}"/>'
                f'<inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{iyy:.3e}" iyz="0" '
                f'izz="{izz:.3e}"/></inertial>'
            )

        finger_pos, finger_neg, palm = self.boxes()
        travel = 0.5 * self.max_opening_m
        links = [
            f'<link name="palm">{inertial(palm_mass_kg, palm.extents_m, palm.center_grasp)}'
            f"{box_xml(palm, palm.center_grasp)}</link>"
        ]
        joints = []
        for box, axis in ((finger_pos, "-1 0 0"), (finger_neg, "1 0 0")):
            links.append(
                f'<link name="{box.name}">'
                f"{inertial(finger_mass_kg, box.extents_m, box.center_grasp)}"
                f"{box_xml(box, box.center_grasp)}</link>"
            )
            joints.append(
                f'<joint name="{box.name}_joint" type="prismatic"><parent link="palm"/>'
                f'<child link="{box.name}"/><origin xyz="0 0 0" rpy="0 0 0"/>'
                f'<axis xyz="{axis}"/><limit lower="0" upper="{travel:.6f}" '
                f'effort="{self.max_grip_force_n}" velocity="0.2"/></joint>'
            )
        body = "".join(links + joints)
        return f'<?xml version="1.0"?><robot name="{self.name}">{body}</robot>\n'
