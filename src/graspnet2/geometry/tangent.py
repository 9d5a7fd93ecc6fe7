"""The tangent frame of a surface normal: where rotations about n are measured from.

Single-object planning sweeps the opening vector r about n from ``e1`` (theta_k = pi k / N_r,
``labelling/sweep.py``), and the network's rotation bins are angles from the same ``e1``
(``data/rotation_bins.py``), so a database rotation index and a bin mean the same direction.
The frame is deterministic: e1 = normalise(h x n) with the helper h = x, or y where n is within
about 26 degrees of x (|n_x| >= 0.9), and e2 = n x e1, so (e1, e2, n) is right-handed.
"""

from __future__ import annotations

import numpy as np

#: |n_x| at or above which the helper axis is y instead of x
HELPER_SWITCH = 0.9


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e1, e2) for (..., 3) unit normals: each (..., 3), unit, with e1 x e2 = n."""
    n = np.asarray(normals, dtype=np.float64)
    helper = np.zeros_like(n)
    use_y = np.abs(n[..., 0]) >= HELPER_SWITCH
    helper[..., 0] = ~use_y
    helper[..., 1] = use_y
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    return e1, e2


def angles_about(normals: np.ndarray, openings: np.ndarray) -> np.ndarray:
    """(...) angle in [0, pi) of each opening vector about its normal, from e1 (r and -r, one
    grasp of a symmetric gripper, give the same angle).
    """
    e1, e2 = tangent_frames(normals)
    r = np.asarray(openings, dtype=np.float64)
    angle = np.arctan2((r * e2).sum(-1), (r * e1).sum(-1))
    return np.mod(angle, np.pi)


def openings_at(normals: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(..., 3) unit opening vectors cos(theta) e1 + sin(theta) e2 (inverse of angles_about)."""
    e1, e2 = tangent_frames(normals)
    a = np.asarray(angles, dtype=np.float64)[..., None]
    return np.cos(a) * e1 + np.sin(a) * e2
