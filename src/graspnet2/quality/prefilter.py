"""Exact two-contact test that proves Q = 0 without building a convex hull."""

from __future__ import annotations

import numpy as np

# The prefilter rejects only lines this far (radians) outside the circular cone, so round-off
# can never reject a grasp the inscribed polyhedral cones would accept.
PREFILTER_MARGIN_RAD = 1e-6


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians between unit vectors, row-wise."""
    return np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(v, axis=-1)
    return v / np.maximum(norm, 1e-300)[..., None], norm


def two_contact_prefilter(
    points: np.ndarray, n_in: np.ndarray, mu: float, torsion: bool
) -> np.ndarray:
    """Two-contact grasps that provably have Q = 0, found without qhull.

    A grasp is rejected only if a twist exists that does non-positive work on every primitive
    wrench of the CIRCULAR friction cones (Farkas: no force closure). The polyhedral cones
    are inscribed in the circular ones, so such a twist also defeats them, and Q = 0 exactly.
    Every angle test keeps ``PREFILTER_MARGIN_RAD`` on the side of not rejecting.

    * Hard contacts (``torsion=False``): Nguyen's test. Force closure needs an internal force
      along the contact line inside both cones (pinching or spreading).
    * Soft fingers (``torsion=True``): the torsion wrenches ``[0, +-k n_i]`` are free pure
      torques, so a violating twist must have its rotation orthogonal to both normals:
      omega along n1 x n2 (or, for parallel normals, the in-plane Nguyen twist). Nguyen's test
      is NOT valid here: such free torsion puts some non-coplanar grasps whose contact line
      leaves a cone in force closure (with a small Q). The exact test for a fixed rotation
      axis omega is: a translation v with u_1 = u_2 = v in both polar cones, or
      ``u_2 - u_1 = s (omega x d)`` with u_i in polar cone i, which reduces to two circular
      sectors (the polar cones projected along omega x d) overlapping.

    Args:
        points: (K, 2, 3) contact points, metres.
        n_in: (K, 2, 3) unit inward normals.
        mu: friction coefficient.
        torsion: whether soft-finger torsion wrenches are part of the wrench set.

    Returns:
        (K,) bool, True where Q = 0 is certain.
    """
    margin = PREFILTER_MARGIN_RAD
    alpha = np.arctan(mu)
    d, length = _unit(points[:, 1] - points[:, 0])
    coincident = length <= 1e-12
    n1, n2 = n_in[:, 0], n_in[:, 1]
    if not torsion:
        a1, a2 = _angle(n1, d), _angle(n2, -d)
        pinch = (a1 <= alpha + margin) & (a2 <= alpha + margin)
        spread = (a1 >= np.pi - alpha - margin) & (a2 >= np.pi - alpha - margin)
        return coincident | ~(pinch | spread)

    beta = 0.5 * np.pi - alpha  # half-angle of the polar cones, whose axes are -n_i
    # Translation: the two polar cones share a direction.
    translation = _angle(n1, n2) < 2.0 * beta - margin
    # Rotation axis orthogonal to both normals (for parallel normals: the Nguyen twist).
    omega, s = _unit(np.cross(n1, n2))
    omega_par, s_par = _unit(np.cross(n1, d))
    parallel = s <= 1e-6
    omega = np.where(parallel[:, None], omega_par, omega)
    axis_ok = ~parallel | (s_par > 1e-6)
    m, m_norm = _unit(np.cross(omega, d))
    # m = 0: a pure rotation about the contact line does no work on anything.
    about_line = axis_ok & (m_norm <= 1e-9)
    rotation = np.zeros_like(translation)
    half, centres = [], []
    for c in (-n1, -n2):
        cm = np.sum(c * m, axis=-1)
        # +-m inside this polar cone: u_i = s m with u_j = 0 is a violating twist.
        rotation |= np.arccos(np.clip(np.abs(cm), 0.0, 1.0)) < beta - margin
        # Otherwise the cone projected along m is a sector around c's projection.
        centre, r = _unit(c - cm[:, None] * m)
        half.append(np.arcsin(np.clip(np.sin(beta) / np.maximum(r, 1e-300), 0.0, 1.0)))
        centres.append(centre)
    rotation |= _angle(centres[0], centres[1]) < half[0] + half[1] - margin
    rotation &= axis_ok & ~about_line
    return coincident | translation | about_line | rotation
