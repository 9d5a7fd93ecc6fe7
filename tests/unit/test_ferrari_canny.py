"""Ferrari-Canny epsilon: analytic cases, invariance, an independent LP, the QP baseline, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from graspnet2.quality import (
    GraspQualityError,
    ferrari_canny,
    ferrari_canny_no_torsion,
    ferrari_canny_per_facet_qp,
    two_contact_prefilter,
)
from graspnet2.quality.wrenches import grasp_wrenches, hard_contact_wrenches
from tests.import_probe import packages_loaded_by, probe_group

MU = 0.2
BOX_HALF = 0.02  # 40 mm box
TS = 1.0 / (BOX_HALF * np.sqrt(3.0))  # 1 / largest centre-to-vertex distance


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _box_pinch(offset=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Contacts on the +-x faces of the 40 mm box, line offset in (y, z); outward normals."""
    y, z = offset
    points = np.array([[[BOX_HALF, y, z], [-BOX_HALF, y, z]]])
    normals = np.array([[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])
    return points, normals


def _tilted(direction: np.ndarray, angle: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors at ``angle`` (rad) from unit ``direction`` (K, 3), random azimuth."""
    a = _unit(np.cross(direction, rng.normal(size=direction.shape)))
    return np.cos(angle)[:, None] * direction + np.sin(angle)[:, None] * a


def _random_two_contact(rng: np.random.Generator, num: int, kind: str):
    """Two-contact grasps (points, OUTWARD normals, center) of several kinds."""
    p1 = rng.normal(scale=0.02, size=(num, 3))
    d = _unit(rng.normal(size=(num, 3)))
    p2 = p1 + rng.uniform(0.005, 0.08, size=(num, 1)) * d
    alpha = np.arctan(MU)
    if kind == "near_boundary":  # contact line close to either cone's boundary, non-coplanar
        n1 = _tilted(d, alpha + rng.uniform(-0.15, 0.3, num), rng)
        n2 = _tilted(-d, alpha + rng.uniform(-0.15, 0.3, num), rng)
    elif kind == "spread":  # fingers pushing apart (an internal grasp)
        n1 = _tilted(-d, rng.uniform(0, 0.4, num), rng)
        n2 = _tilted(d, rng.uniform(0, 0.4, num), rng)
    elif kind == "parallel":  # box-like: exactly opposed normals
        n1 = _tilted(d, rng.uniform(0, 0.4, num), rng)
        n2 = -n1
    elif kind == "random":
        n1, n2 = _unit(rng.normal(size=(num, 3))), _unit(rng.normal(size=(num, 3)))
    else:
        raise ValueError(kind)
    points = np.stack([p1, p2], axis=1)
    outward = -np.stack([n1, n2], axis=1)  # n_i above are inward
    return points, outward, rng.normal(scale=0.01, size=3)


def test_box_pinch_through_centre_is_in_force_closure():
    points, normals = _box_pinch()
    assert ferrari_canny(points, normals, np.zeros(3), mu=MU, torque_scale=TS)[0] > 0
    assert ferrari_canny_no_torsion(points, normals, np.zeros(3), mu=MU, torque_scale=TS)[0] > 0


def test_soft_finger_epsilon_of_the_pinch_is_its_torsion_term():
    # The torsion wrench is the weakest direction: Q equals its magnitude pi r^2 mu * ts.
    points, normals = _box_pinch()
    q = ferrari_canny(points, normals, np.zeros(3), mu=MU, torque_scale=TS)[0]
    torsion = TS * np.pi * 0.005**2 * MU
    assert q == pytest.approx(torsion, rel=1e-3)


@pytest.mark.parametrize("prefilter", [True, False])
def test_tilting_normals_beyond_friction_cone_gives_zero(prefilter):
    points, normals = _box_pinch()
    center = np.zeros(3)
    for angle, closed in ((np.arctan(MU) + 0.02, False), (0.5 * np.arctan(MU), True)):
        rot = Rotation.from_rotvec([0.0, 0.0, angle]).as_matrix()
        tilted = normals @ rot.T  # both normals turn the same way: line leaves both cones
        q = ferrari_canny(points, tilted, center, mu=MU, torque_scale=TS, prefilter=prefilter)
        q_nt = ferrari_canny_no_torsion(
            points, tilted, center, mu=MU, torque_scale=TS, prefilter=prefilter
        )
        assert (q[0] > 0) == closed and (q_nt[0] > 0) == closed


def test_offset_grasp_scores_lower_than_centred():
    centred = _box_pinch()
    offset = _box_pinch((0.01, 0.0))
    center = np.zeros(3)
    for fn in (ferrari_canny, ferrari_canny_no_torsion):
        q0 = fn(*centred, center, mu=MU, torque_scale=TS)[0]
        q1 = fn(*offset, center, mu=MU, torque_scale=TS)[0]
        assert 0 < q1 < q0


def test_invariant_under_rigid_motion():
    rng = np.random.default_rng(0)
    parts = [_random_two_contact(rng, 20, kind) for kind in ("near_boundary", "spread")]
    pinch_p, pinch_n = _box_pinch()
    points = np.concatenate([parts[0][0], parts[1][0], pinch_p])
    normals = np.concatenate([parts[0][1], parts[1][1], pinch_n])
    center = parts[0][2]
    rot = Rotation.random(random_state=1).as_matrix()
    shift = rng.normal(scale=0.3, size=3)
    moved = (points @ rot.T + shift, normals @ rot.T, center @ rot.T + shift)
    for fn in (ferrari_canny, ferrari_canny_no_torsion):
        q = fn(points, normals, center, mu=MU, torque_scale=TS)
        q_moved = fn(*moved, mu=MU, torque_scale=TS)
        assert np.sum(q > 0) >= 5
        np.testing.assert_allclose(q_moved, q, rtol=1e-7, atol=1e-12)


def _lp_interior_margin(w: np.ndarray) -> float:
    """max delta s.t. W^T lam = 0, sum lam = 1, lam >= delta.

    delta* > 0 iff the origin is in the relative interior of conv(W).
    """
    n = len(w)
    c = np.zeros(n + 1)
    c[-1] = -1.0  # maximise delta
    a_eq = np.zeros((w.shape[1] + 1, n + 1))
    a_eq[:-1, :n] = w.T
    a_eq[-1, :n] = 1.0
    b_eq = np.zeros(w.shape[1] + 1)
    b_eq[-1] = 1.0
    a_ub = np.hstack([-np.eye(n), np.ones((n, 1))])  # delta - lam_i <= 0
    res = linprog(
        c, A_ub=a_ub, b_ub=np.zeros(n), A_eq=a_eq, b_eq=b_eq,
        bounds=[(None, None)] * (n + 1), method="highs",
    )  # fmt: skip
    return -res.fun if res.status == 0 else -np.inf


def _lp_ray(w: np.ndarray, u: np.ndarray) -> float:
    """rho(u) = max t s.t. t u in conv(W)."""
    n = len(w)
    c = np.zeros(n + 1)
    c[-1] = -1.0
    a_eq = np.zeros((w.shape[1] + 1, n + 1))
    a_eq[:-1, :n] = w.T
    a_eq[:-1, -1] = -u
    a_eq[-1, :n] = 1.0
    b_eq = np.zeros(w.shape[1] + 1)
    b_eq[-1] = 1.0
    bounds = [(0, None)] * n + [(None, None)]
    res = linprog(c, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    assert res.status == 0
    return -res.fun


def test_agrees_with_independent_lp():
    rng = np.random.default_rng(3)
    parts = [_random_two_contact(rng, 30, kind) for kind in ("near_boundary", "parallel")]
    points = np.concatenate([p[0] for p in parts])
    normals = np.concatenate([p[1] for p in parts])
    center = parts[0][2]
    soft_r = 0.005
    q = ferrari_canny(points, normals, center, mu=MU, torque_scale=TS, prefilter=False)
    q_nt = ferrari_canny_no_torsion(points, normals, center, mu=MU, torque_scale=TS)
    w_soft = grasp_wrenches(points, -normals, center, MU, 8, TS, soft_r)
    w_hard = hard_contact_wrenches(points, -normals, center, MU, 8, TS)
    positives = 0
    for k in range(len(points)):
        scale = np.abs(w_soft[k]).max()
        inside = _lp_interior_margin(w_soft[k]) > 1e-9 * scale
        assert inside == (q[k] > 0), k
        # Hard wrenches: 0 in the relative interior of their hull <=> no_torsion > 0.
        assert (_lp_interior_margin(w_hard[k]) > 1e-9 * scale) == (q_nt[k] > 0), k
        if not inside:
            continue
        positives += 1
        eq = ConvexHull(w_soft[k]).equations
        u_star = eq[np.argmax(eq[:, -1]), :-1]
        assert _lp_ray(w_soft[k], u_star) == pytest.approx(q[k], rel=1e-6)
        for u in _unit(rng.normal(size=(8, 6))):
            assert _lp_ray(w_soft[k], u) >= q[k] * (1 - 1e-7)
    assert positives >= 10 and len(points) - positives >= 10


def test_matches_per_facet_qp_baseline():
    rng = np.random.default_rng(4)
    points, normals, center = _random_two_contact(rng, 8, "parallel")
    pinch_p, pinch_n = _box_pinch((0.004, -0.003))
    points, normals = np.concatenate([points, pinch_p]), np.concatenate([normals, pinch_n])
    q = ferrari_canny(points, normals, center, mu=MU, torque_scale=TS)
    q_qp = ferrari_canny_per_facet_qp(points, normals, center, mu=MU, torque_scale=TS)
    assert np.sum(q > 0) >= 3
    np.testing.assert_array_equal(q > 0, q_qp > 0)
    np.testing.assert_allclose(q_qp, q, rtol=1e-6, atol=0)
    # Three contacts (no prefilter path), fewer cone edges.
    tri = np.array([[[0.02, 0, 0], [-0.01, 0.017, 0], [-0.01, -0.017, 0]]])
    tri_n = _unit(tri)
    a = ferrari_canny(tri, tri_n, np.zeros(3), mu=MU, num_cone_edges=6, torque_scale=TS)
    b = ferrari_canny_per_facet_qp(
        tri, tri_n, np.zeros(3), mu=MU, num_cone_edges=6, torque_scale=TS
    )
    assert a[0] > 0
    np.testing.assert_allclose(b, a, rtol=1e-6)


def test_two_hard_contacts_are_degenerate():
    # No torque about the contact line: the wrenches span 5-D, so Q = 0 even for the ideal
    # pinch. Soft fingers, pad patches or ferrari_canny_no_torsion are the remedies.
    points, normals = _box_pinch()
    for prefilter in (True, False):
        q = ferrari_canny(
            points, normals, np.zeros(3), mu=MU, torque_scale=TS, soft_finger_radius=0.0,
            prefilter=prefilter,
        )  # fmt: skip
        assert q[0] == 0.0
    w = hard_contact_wrenches(points, -normals, np.zeros(3), MU, 8, TS)
    assert np.linalg.matrix_rank(w[0], tol=1e-9) == 5
    # Two 4-corner pads (8 hard contacts) do span 6-D.
    corners = np.array([[0, 1, 1], [0, 1, -1], [0, -1, 1], [0, -1, -1]]) * 0.005
    pads = np.concatenate([points[0, :1] + corners, points[0, 1:] + corners])[None]
    pad_normals = np.repeat(normals, 4, axis=1)
    assert (
        ferrari_canny(pads, pad_normals, np.zeros(3), torque_scale=TS, soft_finger_radius=0)[0] > 0
    )


KINDS = ["near_boundary", "spread", "parallel", "random"]


@pytest.mark.parametrize("kind", KINDS)
def test_prefilter_never_rejects_a_closure(kind):
    rng = np.random.default_rng(10 + KINDS.index(kind))
    points, normals, center = _random_two_contact(rng, 250, kind)
    n_in = -normals
    q = ferrari_canny(points, normals, center, mu=MU, torque_scale=TS, prefilter=False)
    q_nt = ferrari_canny_no_torsion(
        points, normals, center, mu=MU, torque_scale=TS, prefilter=False
    )
    rejected = two_contact_prefilter(points, n_in, MU, torsion=True)
    rejected_hard = two_contact_prefilter(points, n_in, MU, torsion=False)
    assert not np.any(rejected & (q > 0))
    assert not np.any(rejected_hard & (q_nt > 0))
    assert rejected.mean() > 0.3  # the test must exercise rejections
    if kind != "random":
        assert np.mean(q > 0) > 0.1
    # With the prefilter on, the results are identical.
    np.testing.assert_array_equal(ferrari_canny(points, normals, center, mu=MU, torque_scale=TS), q)


def test_nguyen_test_is_not_exact_for_free_torsion():
    # Documented finding: the Dex-Net torsion wrenches [0, +-k n] are free torques, so some
    # non-coplanar grasps whose contact line leaves a friction cone are in force closure.
    rng = np.random.default_rng(7)
    points, normals, center = _random_two_contact(rng, 300, "near_boundary")
    q = ferrari_canny(points, normals, center, mu=MU, torque_scale=TS, prefilter=False)
    nguyen_outside = two_contact_prefilter(points, -normals, MU, torsion=False)
    spurious = nguyen_outside & (q > 0)
    assert spurious.any()
    assert np.max(q[spurious]) < 0.2 * np.max(q)


def test_empty_batch():
    empty = np.zeros((0, 2, 3))
    assert ferrari_canny(empty, empty, np.zeros(3)).shape == (0,)
    assert ferrari_canny_no_torsion(empty, empty, np.zeros(3)).shape == (0,)


@pytest.mark.parametrize(
    "fn", [ferrari_canny, ferrari_canny_no_torsion, ferrari_canny_per_facet_qp]
)
def test_clear_errors(fn):
    points, normals = _box_pinch()
    center = np.zeros(3)
    bad = points.copy()
    bad[0, 1, 2] = np.nan
    with pytest.raises(GraspQualityError, match="NaN"):
        fn(bad, normals, center)
    with pytest.raises(ValueError, match="NaN"):  # GraspQualityError is a ValueError
        fn(points, normals, np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match=r"\(K, C, 3\)"):
        fn(points[0], normals[0], center)
    with pytest.raises(ValueError, match="shape of points"):
        fn(points, normals[:, :1], center)
    with pytest.raises(ValueError, match="center"):
        fn(points, normals, np.zeros(2))
    with pytest.raises(ValueError, match="zero-length"):
        fn(points, np.zeros_like(normals), center)
    with pytest.raises(ValueError, match="mu"):
        fn(points, normals, center, mu=0.0)
    with pytest.raises(ValueError, match="num_cone_edges"):
        fn(points, normals, center, num_cone_edges=2)
    with pytest.raises(ValueError, match="torque_scale"):
        fn(points, normals, center, torque_scale=-1.0)


def test_negative_soft_finger_radius_is_rejected():
    points, normals = _box_pinch()
    with pytest.raises(ValueError, match="soft_finger_radius"):
        ferrari_canny(points, normals, np.zeros(3), soft_finger_radius=-0.001)


@probe_group
def test_quality_imports_no_heavy_stack():
    forbidden = {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh"}
    assert not (forbidden & packages_loaded_by("graspnet2.quality", forbidden))


def test_direct_qhull_engine_gives_convex_hull_equations() -> None:
    """hull.qhull_equations skips ConvexHull's object but must return its facet equations,
    for both qhull option sets the epsilon uses, and raise QhullError where it does."""
    from scipy.spatial import QhullError

    from graspnet2.quality.hull import FAST_OPTIONS, SAFE_OPTIONS, qhull_equations

    rng = np.random.default_rng(2)
    points = np.zeros((60, 2, 3))
    points[:, 0, 0], points[:, 1, 0] = -0.02, 0.02
    points += rng.normal(0.0, 0.002, points.shape)
    normals = np.zeros((60, 2, 3))
    normals[:, 0, 0], normals[:, 1, 0] = -1.0, 1.0
    normals += rng.normal(0.0, 0.1, normals.shape)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    wrenches = np.ascontiguousarray(
        grasp_wrenches(points, -normals, np.zeros(3), 0.2, 8, 30.0, 0.005)
    )
    for w in wrenches:
        for options in (FAST_OPTIONS, SAFE_OPTIONS):
            assert np.array_equal(
                qhull_equations(w, options), ConvexHull(w, qhull_options=options).equations
            )
    flat = np.zeros((10, 6))
    flat[:, :5] = rng.normal(size=(10, 5))  # lower-dimensional: qhull refuses it
    with pytest.raises(QhullError):
        qhull_equations(flat, SAFE_OPTIONS)
