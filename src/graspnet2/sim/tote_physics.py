"""The physics of one scene drop: the objects' bodies in a tote, released, settled, read back."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from graspnet2.objects import ObjectMesh
from graspnet2.sim._obj import write_obj
from graspnet2.sim.client import direct_client

if TYPE_CHECKING:
    from graspnet2.sim.drop import DropConfig


_GRAVITY = 9.81


#: Principal moments below this (kg m^2) are raised to it: Bullet misbehaves on zero inertia.
_MIN_INERTIA = 1e-12


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation matrix (3, 3) drawn from ``rng``."""
    q = rng.normal(size=4)
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()


def principal_frame(obj: ObjectMesh, density_kg_m3: float) -> tuple[np.ndarray, np.ndarray]:
    """The body frame pybullet simulates: origin at the centre of mass, axes along the principal
    axes of inertia.

    Returns:
        T_obj_body: (4, 4) pose of the body frame in the object frame.
        moments: (3,) principal moments of inertia, kg m^2 (floored at 1e-12).
    """
    inertia = obj.inertia_kg_m2(density_kg_m3)
    moments, axes = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    T = np.eye(4)
    T[:3, :3] = axes
    T[:3, 3] = obj.center_of_mass
    return T, np.maximum(moments, _MIN_INERTIA)


def _release_pose(
    obj: ObjectMesh, config: DropConfig, rng: np.random.Generator, pile_top_z: float
) -> np.ndarray:
    """A random object-frame pose whose footprint lies inside the walls, above the pile."""
    R = random_rotation(rng)
    hull = np.asarray(obj.mesh.convex_hull.vertices) @ R.T  # rotated, about the object origin
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    half = 0.5 * config.tote_size_m
    t = np.empty(3)
    for axis in (0, 1):
        a, b = -half - lo[axis], half - hi[axis]
        t[axis] = rng.uniform(a, b) if a < b else 0.5 * (a + b)
    t[2] = pile_top_z + rng.uniform(*config.drop_height_range_m) - lo[2]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


class _TotePhysics:
    """One pybullet DIRECT client with the ground, the tote walls and the dropped objects."""

    def __init__(self, config: DropConfig) -> None:
        self.config = config
        self.steps = 0
        self._tmp = tempfile.TemporaryDirectory(prefix="graspnet2_drop_")
        self.client = direct_client()
        c = self.client
        c.setGravity(0.0, 0.0, -_GRAVITY)
        c.setPhysicsEngineParameter(
            fixedTimeStep=config.timestep_s, numSolverIterations=config.solver_iterations
        )
        ground = c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_PLANE))
        self._set_contact(ground)
        self.walls = [self._wall(i) for i in range(4)]
        self.bodies: dict[int, int] = {}  # object index -> body id
        self.T_body_obj: dict[int, np.ndarray] = {}
        self.hulls: dict[int, np.ndarray] = {}  # object index -> convex hull vertices, object frame

    def __enter__(self) -> _TotePhysics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.client.disconnect()
        finally:
            self._tmp.cleanup()

    def _set_contact(self, body: int) -> None:
        cfg = self.config
        self.client.changeDynamics(
            body,
            -1,
            lateralFriction=cfg.lateral_friction,
            spinningFriction=cfg.spinning_friction,
            rollingFriction=cfg.rolling_friction,
            restitution=cfg.restitution,
        )

    def _wall(self, side: int) -> int:
        cfg = self.config
        half, th, h = 0.5 * cfg.tote_size_m, cfg.wall_thickness_m, cfg.wall_height_m
        length = cfg.tote_size_m + 2 * th  # walls along x overlap the corners
        along_x = side < 2
        extents = (length, th, h) if along_x else (th, cfg.tote_size_m, h)
        offset = (half + 0.5 * th) * (1 if side % 2 == 0 else -1)
        position = (0.0, offset, 0.5 * h) if along_x else (offset, 0.0, 0.5 * h)
        shape = self.client.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[0.5 * e for e in extents]
        )
        body = self.client.createMultiBody(0.0, shape, basePosition=position)
        self._set_contact(body)
        return body

    def add(self, obj: ObjectMesh, T_world_obj: np.ndarray) -> None:
        index = len(self.T_body_obj)
        T_obj_body, moments = principal_frame(obj, self.config.density_kg_m3)
        T_body_obj = np.linalg.inv(T_obj_body)
        pieces = obj.collision_pieces or (obj.mesh.convex_hull,)
        # One OBJ with one group per convex piece: pybullet makes it a compound of convex hulls
        # with every piece (createCollisionShapeArray silently keeps only the first 16).
        path = Path(self._tmp.name) / f"object{index:02d}.obj"
        write_obj(
            path,
            [_transform(T_body_obj, p.vertices) for p in pieces],
            [np.asarray(p.faces) for p in pieces],
        )
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_MESH, fileName=str(path))
        if shape < 0:
            raise RuntimeError(f"pybullet could not build the collision shape of {obj.name!r}")
        T_world_body = np.asarray(T_world_obj, dtype=np.float64) @ T_obj_body
        body = c.createMultiBody(
            baseMass=obj.mass_kg(self.config.density_kg_m3),
            baseCollisionShapeIndex=shape,
            basePosition=T_world_body[:3, 3].tolist(),
            baseOrientation=Rotation.from_matrix(T_world_body[:3, :3]).as_quat().tolist(),
        )
        c.changeDynamics(
            body,
            -1,
            localInertiaDiagonal=moments.tolist(),
            collisionMargin=self.config.collision_margin_m,
        )
        self._set_contact(body)
        self.bodies[index] = body
        self.T_body_obj[index] = T_body_obj
        self.hulls[index] = np.asarray(obj.mesh.convex_hull.vertices)

    def remove(self, index: int) -> None:
        self.client.removeBody(self.bodies.pop(index))

    def remove_walls(self) -> None:
        for body in self.walls:
            self.client.removeBody(body)
        self.walls = []

    def T_world_obj(self, index: int) -> np.ndarray:
        position, quat = self.client.getBasePositionAndOrientation(self.bodies[index])
        T_world_body = np.eye(4)
        T_world_body[:3, :3] = Rotation.from_quat(quat).as_matrix()
        T_world_body[:3, 3] = position
        return T_world_body @ self.T_body_obj[index]

    def pile_top(self) -> float:
        """Highest point of the objects already dropped (0, the ground, when there are none)."""
        # From the hull vertices: pybullet's AABB of a compound is loose (a box around a box).
        tops = [
            _transform(self.T_world_obj(i), h)[:, 2].max()
            for i, h in self.hulls.items()
            if i in self.bodies
        ]
        return max([0.0, *tops])

    def at_rest(self) -> bool:
        cfg = self.config
        for body in self.bodies.values():
            linear, angular = self.client.getBaseVelocity(body)
            if np.linalg.norm(linear) > cfg.settle_velocity_threshold:
                return False
            if np.linalg.norm(angular) > cfg.settle_angular_threshold:
                return False
        return True

    def settle(self, max_steps: int) -> bool:
        """Step until everything is at rest (``settle_checks`` checks in a row) or ``max_steps``.

        Returns:
            Whether rest was reached.
        """
        cfg = self.config
        calm, done = 0, 0
        while done < max_steps:
            n = min(cfg.settle_check_every, max_steps - done)
            for _ in range(n):
                self.client.stepSimulation()
            done += n
            calm = calm + 1 if self.at_rest() else 0
            if calm >= cfg.settle_checks:
                break
        self.steps += done
        return calm >= cfg.settle_checks

    def outside_footprint(self) -> dict[int, str]:
        """Objects whose centre of mass left the tote footprint or fell below the ground."""
        cfg = self.config
        limit = 0.5 * cfg.tote_size_m + cfg.footprint_tolerance_m
        out = {}
        for index, body in self.bodies.items():
            x, y, z = self.client.getBasePositionAndOrientation(body)[0]
            if z < cfg.min_com_z_m:
                out[index] = f"fell below the ground: centre of mass at z = {z:.3f} m"
            elif abs(x) > limit or abs(y) > limit:
                out[index] = (
                    f"outside the tote footprint: centre of mass at (x, y) = ({x:.3f}, {y:.3f}) m, "
                    f"beyond +-{limit:.3f} m"
                )
        return out


def _transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
