"""Contact validation, friction-cone edges and primitive contact wrenches, batched over grasps.

Conventions (Dex-Net style, metres and unit vectors):

* contacts ``points`` (K, C, 3) lie on the object surface, ``normals`` (K, C, 3) are the
  OUTWARD surface normals there; the finger pushes along the inward normal ``n = -normal``;
* cone edge j of contact i is ``f_ij = n_i + mu (cos th_j t1_i + sin th_j t2_i)`` with
  ``th_j = 2 pi j / E``: the polyhedral cone is inscribed in the circular friction cone;
* a wrench is ``[f, torque_scale * (c - center) x f]`` (6,), dimensionless when
  ``torque_scale`` is 1 / (a length of the object);
* a soft finger adds the pure torsion wrenches ``[0, +-torque_scale * pi r^2 mu n_i]``.

The tangent pair (t1, t2) is chosen from the grasp geometry (see ``tangent_frames``) so that
Q is exactly invariant under rigid motions of contacts and centre together.
"""

from __future__ import annotations

import numpy as np

from graspnet2.quality.errors import GraspQualityError

# A projected vector shorter than this fraction of its length has no usable direction.
_TANGENT_RTOL = 1e-6
_MIN_NORMAL_NORM = 1e-12


def validate_contacts(
    points: np.ndarray, normals: np.ndarray, center: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check shapes and finiteness and normalise the normals.

    Args:
        points: (K, C, 3) contact points, metres.
        normals: (K, C, 3) outward surface normals at the contacts (any non-zero length).
        center: (3,) centre of mass, metres.

    Returns:
        points (K, C, 3) float64, unit outward normals (K, C, 3) float64, center (3,) float64.

    Raises:
        GraspQualityError: on a wrong shape, a NaN or infinite value, or a zero normal.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    center = np.asarray(center, dtype=np.float64)
    if points.ndim != 3 or points.shape[-1] != 3:
        raise GraspQualityError(f"points must have shape (K, C, 3), got {points.shape}")
    if normals.shape != points.shape:
        raise GraspQualityError(
            f"normals must have the shape of points {points.shape}, got {normals.shape}"
        )
    if points.shape[1] < 1:
        raise GraspQualityError("each grasp needs at least one contact (C >= 1)")
    if center.shape != (3,):
        raise GraspQualityError(f"center must have shape (3,), got {center.shape}")
    if not np.all(np.isfinite(center)):
        raise GraspQualityError(f"center contains NaN or infinite values: {center}")
    for name, arr in (("points", points), ("normals", normals)):
        bad = ~np.all(np.isfinite(arr), axis=(1, 2))
        if np.any(bad):
            raise GraspQualityError(
                f"{name} contains NaN or infinite values in {int(bad.sum())} grasp(s), first at "
                f"grasp index {int(np.argmax(bad))}; filter invalid contacts before scoring"
            )
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    if np.any(norm < _MIN_NORMAL_NORM):
        raise GraspQualityError("normals contains zero-length vectors")
    return points, normals / norm, center


def validate_cone(mu: float, num_cone_edges: int, torque_scale: float) -> None:
    """Check the friction-cone parameters.

    Raises:
        GraspQualityError: for mu <= 0, fewer than 3 edges, or a non-positive torque_scale.
    """
    if not np.isfinite(mu) or mu <= 0:
        raise GraspQualityError(f"friction coefficient mu must be > 0, got {mu}")
    if int(num_cone_edges) != num_cone_edges or num_cone_edges < 3:
        raise GraspQualityError(f"num_cone_edges must be an integer >= 3, got {num_cone_edges}")
    if not np.isfinite(torque_scale) or torque_scale <= 0:
        raise GraspQualityError(f"torque_scale must be > 0 (1/metres), got {torque_scale}")


def _project_tangent(v: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project v onto the plane orthogonal to unit n; also say where the result has a direction."""
    p = v - np.sum(v * n, axis=-1, keepdims=True) * n
    p_norm = np.linalg.norm(p, axis=-1)
    ok = p_norm > _TANGENT_RTOL * np.maximum(np.linalg.norm(v, axis=-1), _MIN_NORMAL_NORM)
    return p / np.maximum(p_norm, _MIN_NORMAL_NORM)[..., None], ok


def tangent_frames(
    points: np.ndarray, n_in: np.ndarray, center: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangent pairs (t1, t2) with t2 = n x t1, chosen covariantly.

    t1 of contact i is, in order of preference, the tangential part of the direction to the
    next contact (i + 1 mod C), of the direction to the centre, of the first well-defined t1
    of another contact in the same grasp, and (only when the whole grasp is symmetric about
    one line, e.g. an exact antipodal pinch through the centre) of the world axis least
    aligned with n. Every rule is frame-independent except the last, which is only reached
    when the cone phase cannot matter; so Q is invariant under rigid motions.

    Args:
        points: (K, C, 3) contact points, metres.
        n_in: (K, C, 3) unit inward normals.
        center: (3,) centre of mass, metres.

    Returns:
        t1, t2: (K, C, 3) unit tangents.
    """
    K, C, _ = points.shape
    t1 = np.zeros_like(n_in)
    have = np.zeros((K, C), dtype=bool)
    candidates = []
    if C >= 2:
        candidates.append(np.roll(points, -1, axis=1) - points)
    candidates.append(center - points)
    for v in candidates:
        t, ok = _project_tangent(v, n_in)
        take = ok & ~have
        t1[take] = t[take]
        have |= take
    if not np.all(have):
        # Copy the first defined t1 of the grasp (projected) to contacts that have none.
        first = np.argmax(have, axis=1)  # 0 where a grasp has none; masked below
        donor = t1[np.arange(K), first][:, None, :].repeat(C, axis=1)
        t, ok = _project_tangent(donor, n_in)
        take = ok & ~have & np.any(have, axis=1, keepdims=True)
        t1[take] = t[take]
        have |= take
    if not np.all(have):
        # Same rule for n and -n, so opposed contacts get the same cone phase.
        axis = np.eye(3)[np.argmin(np.abs(n_in), axis=-1)]
        t, _ = _project_tangent(axis, n_in)
        t1[~have] = t[~have]
    t2 = np.cross(n_in, t1)
    return t1, t2


def cone_edges(
    n_in: np.ndarray, t1: np.ndarray, t2: np.ndarray, mu: float, num_cone_edges: int
) -> np.ndarray:
    """Edges of the polyhedral friction cone inscribed in the circular one.

    Args:
        n_in: (K, C, 3) unit inward normals.
        t1: (K, C, 3) unit tangents (:func:`tangent_frames`).
        t2: (K, C, 3) the second unit tangents, n x t1.
        mu: Coulomb friction coefficient.
        num_cone_edges: E, number of edges.

    Returns:
        (K, C, E, 3) edge forces, each with unit normal component (not unit length).
    """
    theta = 2.0 * np.pi * np.arange(num_cone_edges) / num_cone_edges
    tangential = (
        np.cos(theta)[:, None] * t1[:, :, None, :] + np.sin(theta)[:, None] * t2[:, :, None, :]
    )
    return n_in[:, :, None, :] + mu * tangential


def hard_contact_wrenches(
    points: np.ndarray,
    n_in: np.ndarray,
    center: np.ndarray,
    mu: float,
    num_cone_edges: int,
    torque_scale: float,
) -> np.ndarray:
    """Primitive wrenches of point contacts with friction.

    Args:
        points: (K, C, 3) contact points, metres.
        n_in: (K, C, 3) unit inward normals.
        center: (3,) centre of mass (torque reference), metres.
        mu: friction coefficient.
        num_cone_edges: E.
        torque_scale: 1/metres; multiplies the torques.

    Returns:
        (K, C * E, 6) wrenches [force, torque_scale * torque].
    """
    t1, t2 = tangent_frames(points, n_in, center)
    forces = cone_edges(n_in, t1, t2, mu, num_cone_edges)  # (K, C, E, 3)
    arms = (points - center)[:, :, None, :]
    torques = torque_scale * np.cross(np.broadcast_to(arms, forces.shape), forces)
    K = points.shape[0]
    return np.concatenate([forces, torques], axis=-1).reshape(K, -1, 6)


def soft_finger_wrenches(
    n_in: np.ndarray, mu: float, torque_scale: float, soft_finger_radius: float
) -> np.ndarray:
    """Pure torsion wrenches of soft fingers, two per contact.

    Args:
        n_in: (K, C, 3) unit inward normals.
        mu: friction coefficient.
        torque_scale: 1/metres.
        soft_finger_radius: contact patch radius r, metres.

    Returns:
        (K, 2 C, 6) wrenches [0, +-torque_scale * pi r^2 mu n_i].
    """
    K, C, _ = n_in.shape
    torsion = torque_scale * np.pi * soft_finger_radius**2 * mu * n_in
    w = np.zeros((K, C, 2, 6))
    w[:, :, 0, 3:] = torsion
    w[:, :, 1, 3:] = -torsion
    return w.reshape(K, 2 * C, 6)


def grasp_wrenches(
    points: np.ndarray,
    n_in: np.ndarray,
    center: np.ndarray,
    mu: float,
    num_cone_edges: int,
    torque_scale: float,
    soft_finger_radius: float,
) -> np.ndarray:
    """All primitive wrenches of each grasp: cone edges, plus torsion when r > 0.

    Returns:
        (K, C * E [+ 2 C], 6) wrenches.
    """
    w = hard_contact_wrenches(points, n_in, center, mu, num_cone_edges, torque_scale)
    if soft_finger_radius > 0:
        w = np.concatenate(
            [w, soft_finger_wrenches(n_in, mu, torque_scale, soft_finger_radius)], axis=1
        )
    return w
