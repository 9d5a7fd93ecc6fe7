"""Collision sweep of the open gripper along -n: the deepest collision-free approach distance.

Method (exact for a point cloud, conservative by construction): for a grasp point p with
outward normal n, every surface sample q has tangent coordinates (u, v) and a depth below
the tangent plane h = -(q - p).n. A gripper box whose leading face sits at grasp-frame
z = z_lead first touches q, when swept in from far away, at approach distance
d = h - z_lead (fingers: z_lead = 0; palm: z_lead = -finger_length). So

    d_deepest(theta) = min over boxes b, over samples q in b's footprint at rotation theta,
                       of h(q) - z_lead(b).

Footprints are rasterised once per gripper onto a tangent-plane grid (cell 1 mm by default),
inflated by a margin that covers the gaps between surface samples; per grasp point the
samples are binned into a min-depth map and each rotation is a gather + min. All 36
rotations of a point cost well under a millisecond.
"""

from __future__ import annotations

import numpy as np

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.geometry.tangent import tangent_frames
from graspnet2.validation import checked, frozen_config


@frozen_config(ValueError, prefix="SweepConfig.")
class SweepConfig:
    """Resolution of the sweep.

    Attributes:
        cell_size_m: tangent-plane grid cell.
        margin_m: footprint inflation, so that surface between samples is not missed.
        sample_spacing_m: target spacing of the dense surface samples the sweep uses.
        max_samples: cap on the number of dense samples (large objects).
        clearance_m: the deepest approach stops this far before the first touch, so the
            gripper at d_deepest is strictly collision-free (a touching pose counts as a
            collision for python-fcl, e.g. in scene collision checks).
    """

    cell_size_m: float = checked(0.001, gt=0)
    margin_m: float = checked(0.001, ge=0)
    sample_spacing_m: float = checked(0.0015, gt=0)
    max_samples: int = 200_000
    clearance_m: float = checked(0.0005, ge=0)


def tangent_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic right-handed orthonormal pair (e1, e2) with e1 x e2 = n
    (:func:`graspnet2.geometry.tangent.tangent_frames`, which the rotation bins share).
    """
    return tangent_frames(np.asarray(normal, dtype=np.float64))


def rotation_angles(num_rotations: int) -> np.ndarray:
    """Rotations of r about n: theta_k = pi k / N_r.

    Half a turn suffices: the gripper is symmetric, so theta and theta + pi are one grasp.
    """
    return np.pi * np.arange(num_rotations) / num_rotations


def opening_vectors(normal: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(R, 3) unit opening vectors r_theta = cos(theta) e1 + sin(theta) e2 for one normal."""
    e1, e2 = tangent_basis(normal)
    return np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2


class ApproachSweep:
    """Deepest collision-free approach distance for all rotations of a grasp point.

    Args:
        gripper: the gripper, swept fully open.
        num_rotations: N_r rotations over half a turn (see :func:`rotation_angles`).
        config: grid resolution and margins.
    """

    def __init__(self, gripper: GripperSpec, num_rotations: int, config: SweepConfig) -> None:
        if num_rotations < 1:
            raise ValueError("num_rotations must be >= 1")
        self.gripper = gripper
        self.config = config
        self.angles = rotation_angles(num_rotations)
        c = config.cell_size_m
        boxes = gripper.boxes()
        bounds = [box.bounds_grasp() for box in boxes]
        reach = max(np.hypot(*np.abs(b[:, :2]).max(axis=0)) for b in bounds) + config.margin_m + c
        self._half_cells = int(np.ceil(reach / c))
        self._side = 2 * self._half_cells + 1
        self._reach = self._half_cells * c + 0.5 * c
        centers = (np.arange(self._side) - self._half_cells) * c
        cu, cv = np.meshgrid(centers, centers, indexing="ij")  # cell (i, j): u = i, v = j
        cu, cv = cu.ravel(), cv.ravel()
        grow = config.margin_m + 0.5 * np.sqrt(2.0) * c  # cell half-diagonal: conservative
        self._z_lead = np.array([b[1, 2] for b in bounds])  # leading face z of each box
        index_lists: list[np.ndarray] = []
        for theta in self.angles:
            x = cu * np.cos(theta) + cv * np.sin(theta)
            y = cu * np.sin(theta) - cv * np.cos(theta)
            for b in bounds:
                inside = (
                    (x >= b[0, 0] - grow)
                    & (x <= b[1, 0] + grow)
                    & (y >= b[0, 1] - grow)
                    & (y <= b[1, 1] + grow)
                )
                index_lists.append(np.flatnonzero(inside))
        self._gather = np.concatenate(index_lists)
        lengths = np.array([len(ix) for ix in index_lists])
        self._offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self._num_boxes = len(boxes)

    def deepest(self, samples: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """d_deepest for every rotation.

        Args:
            samples: (P, 3) dense surface samples of the object, metres (object frame).
            point: (3,) grasp point p on the surface.
            normal: (3,) outward unit normal n at p.

        Returns:
            (R,) deepest collision-free approach distance in metres per rotation (may be
            negative when the gripper collides before reaching the surface).
        """
        e1, e2 = tangent_basis(normal)
        rel = samples - point
        u = rel @ e1
        v = rel @ e2
        near = (np.abs(u) < self._reach) & (np.abs(v) < self._reach)
        c = self.config.cell_size_m
        i = np.rint(u[near] / c).astype(np.int64) + self._half_cells
        j = np.rint(v[near] / c).astype(np.int64) + self._half_cells
        h = -(rel[near] @ normal)
        depth_map = np.full(self._side * self._side, np.inf)
        np.minimum.at(depth_map, i * self._side + j, h)
        centre = self._half_cells * self._side + self._half_cells
        depth_map[centre] = min(depth_map[centre], 0.0)  # p itself lies on the surface
        gathered = depth_map[self._gather]
        h_min = np.minimum.reduceat(gathered, self._offsets)
        # reduceat returns the element itself for empty segments; empty footprints cannot occur
        # for the palm (it covers the centre) but may for fingers when nothing is beside p.
        empty = np.diff(np.concatenate([self._offsets, [len(gathered)]])) == 0
        h_min[empty] = np.inf
        per_box = h_min.reshape(len(self.angles), self._num_boxes) - self._z_lead[None, :]
        return per_box.min(axis=1) - self.config.clearance_m
