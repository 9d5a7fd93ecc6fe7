"""Ferrari-Canny epsilon quality Q_fc (paper eq. 3) of batched contact sets, and its variants.

See ``graspnet2.quality.wrenches`` for the contact, cone and wrench conventions and
docs/quality.md for the measured behaviour. Wrenches are built for all grasps at once; only
the per-grasp convex hull is a Python loop.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from graspnet2.quality.errors import GraspQualityError
from graspnet2.quality.hull import hull_epsilon, hull_epsilon_per_facet_qp
from graspnet2.quality.prefilter import two_contact_prefilter
from graspnet2.quality.wrenches import (
    grasp_wrenches,
    hard_contact_wrenches,
    validate_cone,
    validate_contacts,
)

# Singular values below this fraction of the largest are directions the wrenches do not span.
SPAN_RTOL = 1e-8


def _prepare(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float,
    num_cone_edges: int,
    torque_scale: float,
    soft_finger_radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated points, unit INWARD normals and centre."""
    points, normals, center = validate_contacts(points, normals, center)
    validate_cone(mu, num_cone_edges, torque_scale)
    if not np.isfinite(soft_finger_radius) or soft_finger_radius < 0:
        raise GraspQualityError(
            f"soft_finger_radius must be >= 0 metres (0: hard contacts), got {soft_finger_radius}"
        )
    return points, -normals, center


def _candidates(
    points: np.ndarray, n_in: np.ndarray, mu: float, torsion: bool, prefilter: bool
) -> np.ndarray:
    if prefilter and points.shape[1] == 2:
        return ~two_contact_prefilter(points, n_in, mu, torsion)
    return np.ones(points.shape[0], dtype=bool)


def _score_full_space(
    epsilon: Callable[[np.ndarray], float],
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float,
    num_cone_edges: int,
    torque_scale: float,
    soft_finger_radius: float,
    prefilter: bool,
) -> np.ndarray:
    points, n_in, center = _prepare(
        points, normals, center, mu, num_cone_edges, torque_scale, soft_finger_radius
    )
    q = np.zeros(points.shape[0])
    if soft_finger_radius == 0 and points.shape[1] <= 2:
        # Nothing resists torque about the contact line: rank <= 5, Q = 0 for every grasp.
        return q
    todo = np.flatnonzero(_candidates(points, n_in, mu, soft_finger_radius > 0, prefilter))
    if todo.size == 0:
        return q
    w = grasp_wrenches(
        points[todo], n_in[todo], center, mu, num_cone_edges, torque_scale, soft_finger_radius
    )
    for k, wk in zip(todo, w, strict=True):
        q[k] = epsilon(wk)
    return q


def ferrari_canny(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = 0.2,
    num_cone_edges: int = 8,
    torque_scale: float = 1.0,
    soft_finger_radius: float = 0.005,
    *,
    prefilter: bool = True,
) -> np.ndarray:
    """Ferrari-Canny epsilon Q_fc in the full 6-D wrench space.

    Q_fc is the distance from the origin to the nearest facet of the convex hull of all
    primitive wrenches (cone edges and, if ``soft_finger_radius > 0``, torsion wrenches),
    and 0 unless the origin is strictly inside (no force closure). Two hard point contacts
    (``soft_finger_radius=0``) always give 0: their wrenches span only 5 dimensions (no
    torque about the contact line), see ``ferrari_canny_no_torsion``.

    Args:
        points: (K, C, 3) contact points, metres.
        normals: (K, C, 3) OUTWARD unit surface normals at the contacts.
        center: (3,) centre of mass (torque reference), metres.
        mu: Coulomb friction coefficient, > 0.
        num_cone_edges: edges E of each polyhedral friction cone, >= 3.
        torque_scale: 1/metres, multiplies torques (label generation passes 1 / the largest
            distance from the centre of mass to a mesh vertex).
        soft_finger_radius: soft-contact patch radius r in metres; 0 for hard contacts.
        prefilter: for C == 2, skip qhull where ``two_contact_prefilter`` proves Q = 0
            (exact, so results do not change; with soft fingers that test is not Nguyen's,
            see there). Tests and benchmarks turn it off.

    Returns:
        (K,) Q_fc >= 0, in the units of the (force, torque_scale * torque) wrenches.

    Raises:
        GraspQualityError (a ValueError): on wrong shapes, NaN/inf inputs or bad parameters.
    """
    return _score_full_space(
        hull_epsilon,
        points,
        normals,
        center,
        mu,
        num_cone_edges,
        torque_scale,
        soft_finger_radius,
        prefilter,
    )


def ferrari_canny_per_facet_qp(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = 0.2,
    num_cone_edges: int = 8,
    torque_scale: float = 1.0,
    soft_finger_radius: float = 0.005,
) -> np.ndarray:
    """``ferrari_canny`` computed the straightforward Dex-Net way: one QP per hull facet.

    Same arguments, result and errors as ``ferrari_canny`` (no prefilter). Used only as the
    speed baseline and as an independent cross-check.
    """
    return _score_full_space(
        hull_epsilon_per_facet_qp,
        points,
        normals,
        center,
        mu,
        num_cone_edges,
        torque_scale,
        soft_finger_radius,
        prefilter=False,
    )


def ferrari_canny_no_torsion(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = 0.2,
    num_cone_edges: int = 8,
    torque_scale: float = 1.0,
    *,
    prefilter: bool = True,
) -> np.ndarray:
    """Epsilon of hard-contact wrenches inside the subspace they span.

    Two point contacts cannot resist torque about the line joining them, so their wrenches
    span 5 of the 6 dimensions and the full-space epsilon is 0 for every grasp. This variant
    drops the directions the wrenches do not span (SVD, singular values below
    ``SPAN_RTOL`` times the largest) and measures the origin-to-nearest-facet distance of the
    hull in the remaining subspace: the grasp's resistance to every disturbance except
    twisting about the jaw axis. With contacts that do span 6-D (e.g. pad patches) it equals
    the hard-contact ``ferrari_canny``. It is not a force-closure verdict: combine it with
    Q_b from the full-space (soft-finger) ``ferrari_canny``.

    Args:
        points: (K, C, 3) contact points, metres.
        normals: (K, C, 3) OUTWARD unit surface normals at the contacts.
        center: (3,) centre of mass, metres.
        mu: friction coefficient, > 0.
        num_cone_edges: edges per cone, >= 3.
        torque_scale: 1/metres, multiplies torques.
        prefilter: for C == 2, skip grasps that fail Nguyen's test (the contact line leaves
            a friction cone): exact, their subspace epsilon is 0 as well.

    Returns:
        (K,) epsilon >= 0 in the spanned subspace.

    Raises:
        GraspQualityError (a ValueError): on wrong shapes, NaN/inf inputs or bad parameters.
    """
    points, n_in, center = _prepare(points, normals, center, mu, num_cone_edges, torque_scale, 0.0)
    q = np.zeros(points.shape[0])
    todo = np.flatnonzero(_candidates(points, n_in, mu, False, prefilter))
    if todo.size == 0:
        return q
    w = hard_contact_wrenches(points[todo], n_in[todo], center, mu, num_cone_edges, torque_scale)
    _, s, vt = np.linalg.svd(w, full_matrices=False)  # batched: (G, 6), (G, 6, 6)
    rank = np.sum(s > SPAN_RTOL * s[:, :1], axis=1)
    for k, wk, vk, rk in zip(todo, w, vt, rank, strict=True):
        q[k] = hull_epsilon(wk @ vk[:rk].T)
    return q
