"""The pieces :class:`graspnet2.sim.gripper.SimGripper` is built from: its pybullet body, the pose
conversions of its motion, and the records of one grasp attempt (metres, newtons).
"""

from __future__ import annotations

import tempfile
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from graspnet2.geometry.gripper import GripperSpec


@dataclass
class Motion:
    """A palm motion so far: the physics steps taken and the bodies touched; for a motion
    that a contact stopped, where: the gripper part (``"palm"`` or ``"finger"``) of the contact
    nearest the goal's fingertips, and its height above them along the approach, metres.
    """

    steps: int = 0
    contacts: set[int] = field(default_factory=set)
    touch_part: str | None = None
    touch_above_tips_m: float = float("nan")


@dataclass
class Measurement:
    """What ``execute_grasp(measure=True)`` samples at every step of closing, lift and hold."""

    objects: set[int] | None = None
    deepest_m: float = 0.0
    held_forces: list[tuple[float, float]] = field(default_factory=list)
    holding: bool = False
    body: int | None = None


@dataclass(frozen=True)
class Attempt:
    """A grasp up to the end of the hold: what judging its lift needs."""

    candidates: set[int] | None
    grasped: set[int]
    z_before: dict[int, float]
    approach: Motion
    fraction: float
    steps: int
    measurement: Measurement | None


def body_heights(client: BulletClient, gripper_body: int) -> dict[int, float]:
    """{body: height of its base, metres} of every body in the world but the gripper."""
    bodies = [client.getBodyUniqueId(k) for k in range(client.getNumBodies())]
    return {b: client.getBasePositionAndOrientation(b)[0][2] for b in bodies if b != gripper_body}


def locate_touch(
    motion: Motion,
    T_goal: np.ndarray,
    points: Sequence[Any],
    fingers: Collection[int],
) -> None:
    """Record on ``motion`` the contact nearest the goal's fingertips: its gripper part and
    height above them (the goal frame's z is the approach, the tips at z = 0).

    Args:
        motion: the stopped motion.
        T_goal: (4, 4) where the grasp frame was headed.
        points: the gripper's pybullet contact rows that count (linkIndexA is its part).
        fingers: the finger link indices (any other link is the palm).
    """
    touching = list(points)
    if not touching:
        return
    T_goal_world = np.linalg.inv(T_goal)
    heights = [
        -(T_goal_world[:3, :3] @ np.asarray(p[6]) + T_goal_world[:3, 3])[2] for p in touching
    ]
    k = int(np.argmin(heights))
    motion.touch_part = "finger" if touching[k][3] in fingers else "palm"
    motion.touch_above_tips_m = float(heights[k])


def measured(m: Measurement | None) -> tuple[float, float]:
    """(squeeze_n, penetration_m) of a measured attempt; NaN, NaN without a measurement."""
    if m is None:
        return float("nan"), float("nan")
    forces = np.array(m.held_forces).reshape(-1, 2)
    squeeze = float(forces.mean(axis=0).min()) if len(forces) else float("nan")
    return squeeze, float(m.deepest_m)


def body_ids(bodies: Collection[int]) -> tuple[int, ...]:
    """Body ids as a sorted tuple of ints (for records and messages)."""
    return tuple(sorted(int(b) for b in bodies))


def load_gripper_body(client: BulletClient, spec: GripperSpec, park: np.ndarray) -> int:
    """Load the gripper's URDF into the world at the ``park`` pose; its body id."""
    with tempfile.TemporaryDirectory(prefix="graspnet2_gripper_") as tmp:
        path = Path(tmp) / "gripper.urdf"
        path.write_text(spec.to_urdf())
        return client.loadURDF(
            str(path),
            basePosition=park[:3, 3].tolist(),
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )


def pose_matrix(position: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The (4, 4) pose of rotation ``R`` at ``position``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position
    return T


#: rotation matrix bytes -> quaternion: the palm keeps its orientation through a motion, and
#: scipy's conversion of the same matrix at every physics step was 15 % of a grasp's wall time
_QUATERNIONS: dict[bytes, list[float]] = {}


def position_quat(T: np.ndarray) -> tuple[list[float], list[float]]:
    """A (4, 4) pose as pybullet's (position, quaternion xyzw) lists."""
    R = np.ascontiguousarray(T[:3, :3], dtype=np.float64)
    key = R.tobytes()
    quat = _QUATERNIONS.get(key)
    if quat is None:  # the same matrix gives the same quaternion: the cache changes no result
        if len(_QUATERNIONS) >= 256:
            _QUATERNIONS.clear()
        quat = _QUATERNIONS[key] = Rotation.from_matrix(R).as_quat().tolist()
    return T[:3, 3].tolist(), list(quat)
