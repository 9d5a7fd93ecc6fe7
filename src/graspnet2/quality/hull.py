"""Epsilon of a wrench set: distance from the origin to the boundary of its convex hull."""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls
from scipy.spatial import ConvexHull, QhullError

# The origin counts as strictly inside only if it is farther than this fraction of the largest
# wrench norm from every facet; below it the verdict is within qhull's round-off.
INSIDE_RTOL = 1e-9


# qhull without pre-merging is about 4x faster on the 16-20 point 6-D wrench sets of two
# contacts and agrees with the default ("Qx Qt") to ~1e-9 relative (4000 random grasps,
# docs/quality.md). It fails on sets with many coplanar points (pad contacts), so every
# result is checked and the default options are the fallback.
FAST_OPTIONS = "Q0 Qt"
SAFE_OPTIONS = "Qx Qt"


try:  # ConvexHull's own qhull engine; private, so every use has ConvexHull as the fallback
    from scipy.spatial._qhull import _Qhull
except ImportError:  # pragma: no cover - a SciPy without it
    _Qhull = None


def qhull_equations(points: np.ndarray, options: str) -> np.ndarray:
    """``ConvexHull(points, qhull_options=options).equations``, without the ConvexHull object.

    ConvexHull also builds simplices, neighbours, vertices and coplanar lists that the epsilon
    never reads: calling its engine directly is 20 % faster on the 16-20 point wrench sets,
    with the same equations (tests/unit/test_ferrari_canny.py compares them).

    Raises:
        QhullError: when qhull fails, as ConvexHull does.
    """
    if _Qhull is not None:
        try:
            engine = _Qhull(b"i", points, options.encode(), required_options=b"Qt")
        except TypeError:  # an engine whose signature changed: the public API
            return ConvexHull(points, qhull_options=options).equations
        try:
            engine.triangulate()  # as ConvexHull does: facets as simplices (a no-op after Qt)
            return engine.get_simplex_facet_array()[2]
        finally:
            engine.close()
    return ConvexHull(points, qhull_options=options).equations


def _hull_equations(points: np.ndarray, fast: bool) -> np.ndarray | None:
    """Facet equations (F, D + 1) of conv(points), or None when qhull finds it degenerate."""
    tol = INSIDE_RTOL * float(np.max(np.abs(points)))
    if fast:
        try:
            eq = qhull_equations(points, FAST_OPTIONS)
            # A sound hull has every input point on the inner side of every facet.
            if float(np.max(points @ eq[:, :-1].T + eq[:, -1])) <= tol:
                return eq
        except QhullError:
            pass
    try:
        return qhull_equations(points, SAFE_OPTIONS)
    except QhullError:
        return None


def hull_epsilon(wrenches: np.ndarray, fast: bool = True) -> float:
    """Origin-to-nearest-facet distance of conv(wrenches), 0 unless the origin is strictly inside.

    Uses qhull's facet equations ``a . x + b <= 0`` with unit ``a``: the origin is inside
    when every offset b is negative and -b is its distance to that facet's hyperplane; for a
    convex polytope containing the origin the nearest hyperplane gives the boundary distance.

    Args:
        wrenches: (N, D) points, D >= 1.
        fast: try qhull without pre-merging first (checked, with fallback); False runs
            only the default options (for benchmarks).

    Returns:
        epsilon >= 0 (units of the wrenches). 0 also when qhull finds the set degenerate
        (lower-dimensional: then the origin cannot be strictly inside in D dimensions).
    """
    tol = INSIDE_RTOL * float(np.max(np.linalg.norm(wrenches, axis=1)))
    if wrenches.shape[1] == 1:  # qhull needs D >= 2; a 1-D hull is an interval
        eps = min(-float(wrenches.min()), float(wrenches.max()))
        return eps if eps > tol else 0.0
    eq = _hull_equations(np.ascontiguousarray(wrenches, dtype=np.float64), fast)
    if eq is None:
        return 0.0
    eps = -float(np.max(eq[:, -1]))
    return eps if eps > tol else 0.0


def _min_norm_in_simplex(vertices: np.ndarray) -> float:
    """The minimum of ||V^T lam|| over lam >= 0, sum lam = 1 (conv(vertices)'s distance to 0).

    Solved exactly as an NNLS: minimising ||V^T lam||^2 + m^2 (sum lam - 1)^2 over lam >= 0
    gives s * lam* with s = m^2 / (m^2 + d^2), so renormalising by sum(lam) recovers lam*.

    Args:
        vertices: (M, D) points.
    """
    scale = max(float(np.max(np.abs(vertices))), 1e-300)
    a = np.vstack([vertices.T / scale, np.ones((1, vertices.shape[0]))])
    b = np.zeros(a.shape[0])
    b[-1] = 1.0
    lam, _ = nnls(a, b)
    total = lam.sum()
    if total <= 0:
        return float(np.min(np.linalg.norm(vertices, axis=1)))
    return float(np.linalg.norm(vertices.T @ (lam / total)))


def hull_epsilon_per_facet_qp(wrenches: np.ndarray) -> float:
    """Dex-Net-style epsilon: one small QP per hull facet, the minimum over facets.

    The verdict is a QP too: the closest point of the whole hull to the origin must be the
    origin itself. Slow on purpose: it is the speed baseline and an independent cross-check
    of ``hull_epsilon``.

    Args:
        wrenches: (N, D) points.

    Returns:
        epsilon >= 0, 0 when the origin is not strictly inside or the set is degenerate.
    """
    tol = INSIDE_RTOL * float(np.max(np.linalg.norm(wrenches, axis=1)))
    if _min_norm_in_simplex(wrenches) > tol:
        return 0.0
    try:
        hull = ConvexHull(wrenches, qhull_options=SAFE_OPTIONS)
    except QhullError:
        return 0.0
    eps = min(_min_norm_in_simplex(wrenches[facet]) for facet in hull.simplices)
    return eps if eps > tol else 0.0
