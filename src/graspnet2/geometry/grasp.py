"""Grasps g = (p, n, r, d) of paper III.B, batched, and their 4x4 poses.

Conventions (metres, unit vectors):

* ``p`` (K, 3): grasp point on the surface.
* ``n`` (K, 3): the approaching vector of the paper, stored as the OUTWARD surface normal
  at ``p``; the gripper travels along ``-n`` towards the object.
* ``r`` (K, 3): the opening vector, orthogonal to ``n``. ``r`` and ``-r`` describe the same
  grasp because the gripper is symmetric; ``canonical_opening`` picks one sign.
* ``d`` (K,): approach distance: the fingertips reach ``p - d n``.

``T_obj_grasp`` (K, 4, 4) maps grasp-frame coordinates into the object (or scene) frame with
the grasp frame of ``geometry/gripper.py``: origin at the fingertip midpoint ``p - d n``,
x = r, z = -n, y = z x x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspnet2.exceptions import GraspFrameError

_EPS = 1e-9


def _as_vectors(name: str, v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise GraspFrameError(f"{name} must have shape (K, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise GraspFrameError(f"{name} contains NaN or infinite values")
    return v


def _unit(name: str, v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < _EPS):
        raise GraspFrameError(f"{name} contains zero-length vectors")
    return v / norm


def orthogonalize_opening(approach: np.ndarray, opening: np.ndarray) -> np.ndarray:
    """Project ``r`` onto the plane orthogonal to ``n`` and normalise it (paper eq. 8).

    Args:
        approach: (K, 3) unit approach vectors n.
        opening: (K, 3) opening vectors r (any length, not parallel to n).

    Returns:
        (K, 3) unit vectors orthogonal to n.

    Raises:
        GraspFrameError: when r is (nearly) parallel to n.
    """
    n = _unit("approach", _as_vectors("approach", approach))
    r = _as_vectors("opening", opening)
    r_perp = r - np.sum(r * n, axis=1, keepdims=True) * n
    if np.any(np.linalg.norm(r_perp, axis=1) < 1e-6 * np.maximum(np.linalg.norm(r, axis=1), _EPS)):
        raise GraspFrameError("opening vector parallel to the approach vector")
    return _unit("opening", r_perp)


def canonical_opening(opening: np.ndarray) -> np.ndarray:
    """Choose the sign of each r so that r and -r map to the same vector.

    The sign is fixed by the first component whose magnitude exceeds 1e-6, made positive.
    """
    r = np.asarray(opening, dtype=np.float64)
    significant = np.abs(r) > 1e-6
    first = np.argmax(significant, axis=-1)
    lead = np.take_along_axis(r, first[..., None], axis=-1)
    return np.where(lead < 0, -r, r)


def opening_angle_rad(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angle between opening vectors modulo the gripper symmetry, in [0, pi/2] radians."""
    a = np.asarray(r_a, dtype=np.float64)
    b = np.asarray(r_b, dtype=np.float64)
    cos = np.abs(np.sum(a * b, axis=-1)) / np.maximum(
        np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), _EPS
    )
    return np.arccos(np.clip(cos, 0.0, 1.0))


@dataclass(frozen=True)
class GraspBatch:
    """K grasps (p, n, r, d); see the module docstring for conventions.

    Use :meth:`create` to build one: it validates, normalises and orthogonalises.
    """

    points: np.ndarray  # (K, 3) p, metres
    approach: np.ndarray  # (K, 3) n, outward surface normal (unit)
    opening: np.ndarray  # (K, 3) r, unit, orthogonal to n
    depth: np.ndarray  # (K,) d, metres

    @classmethod
    def create(
        cls,
        points: np.ndarray,
        approach: np.ndarray,
        opening: np.ndarray,
        depth: np.ndarray | float,
    ) -> GraspBatch:
        """K validated grasps: n normalised, r orthogonalised against n, d broadcast to (K,)."""
        p = _as_vectors("points", points)
        n = _unit("approach", _as_vectors("approach", approach))
        r = orthogonalize_opening(n, opening)
        d = np.broadcast_to(np.asarray(depth, dtype=np.float64), (p.shape[0],)).copy()
        if n.shape[0] != p.shape[0] or r.shape[0] != p.shape[0]:
            raise GraspFrameError(
                f"points, approach and opening must have the same K, got "
                f"{p.shape[0]}, {n.shape[0]}, {r.shape[0]}"
            )
        if not np.all(np.isfinite(d)):
            raise GraspFrameError("depth contains NaN or infinite values")
        return cls(p, n, r, d)

    @classmethod
    def from_poses(cls, T_obj_grasp: np.ndarray, depth: np.ndarray | float) -> GraspBatch:
        """Inverse of :meth:`poses`: recover (p, n, r) from (K, 4, 4) poses and depths d."""
        T = np.asarray(T_obj_grasp, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise GraspFrameError(f"T_obj_grasp must have shape (K, 4, 4), got {T.shape}")
        R = T[:, :3, :3]
        should_be_identity = np.einsum("kji,kjl->kil", R, R)
        if not np.allclose(should_be_identity, np.eye(3), atol=1e-6):
            raise GraspFrameError("T_obj_grasp rotation blocks are not orthonormal")
        d = np.broadcast_to(np.asarray(depth, dtype=np.float64), (T.shape[0],))
        n = -R[:, :, 2]
        r = R[:, :, 0]
        p = T[:, :3, 3] + d[:, None] * n
        return cls.create(p, n, r, d)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def __getitem__(self, index: int | slice | np.ndarray) -> GraspBatch:
        idx = np.atleast_1d(np.arange(len(self))[index])
        return GraspBatch(self.points[idx], self.approach[idx], self.opening[idx], self.depth[idx])

    @property
    def fingertip_centers(self) -> np.ndarray:
        """(K, 3) midpoint of the fingertips, ``p - d n``."""
        return self.points - self.depth[:, None] * self.approach

    def poses(self) -> np.ndarray:
        """(K, 4, 4) T_obj_grasp in the grasp-frame convention of the module docstring."""
        z = -self.approach
        x = self.opening
        y = np.cross(z, x)
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, 0] = x
        T[:, :3, 1] = y
        T[:, :3, 2] = z
        T[:, :3, 3] = self.fingertip_centers
        return T

    def canonical(self) -> GraspBatch:
        """The same grasps with r's sign fixed by :func:`canonical_opening`."""
        return GraspBatch(self.points, self.approach, canonical_opening(self.opening), self.depth)

    def transformed(self, T_new_obj: np.ndarray) -> GraspBatch:
        """Express the grasps in another frame given the (4, 4) pose of the old frame in it."""
        T = np.asarray(T_new_obj, dtype=np.float64)
        R, t = T[:3, :3], T[:3, 3]
        return GraspBatch(
            self.points @ R.T + t, self.approach @ R.T, self.opening @ R.T, self.depth.copy()
        )
