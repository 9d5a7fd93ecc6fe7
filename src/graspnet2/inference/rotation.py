"""Inference-time refinement of the opening vector r: a local search about n in the observed cloud.

The network regresses r with a large error (about 30 deg on validation, docs/inference.md) while
the cloud around a grasp point shows which closing directions give a grasp: the fingers must
descend beside the object, not land on it, and the pads should meet surfaces whose normals lie
along the closing direction. :func:`refine_openings` tries, for every candidate (p, n, r), the
rotations of r about n within ``window_deg`` of the network's r (r and -r are one grasp, so
+-90 deg would be every rotation) and keeps the best by this score of the observed cloud:

* ``d(theta)``: eq. 4's approach distance for the two fingers at that rotation (the points in
  their footprints between ``reach_above_m`` before p and d_max past it, less the clearance);
  the palm is left to eq. 4 and the collision filter, which run afterwards on the chosen r;
* the closing region at that depth: the points between the open fingers (|x| < opening / 2,
  |y| < finger width / 2, from the palm to 2 mm short of the fingertips), as
  ``geometry/approach.py``'s width;
* the contact patch on each side: the region points within ``contact_band_m`` of the outermost
  one (the first the closing pad touches), and its antipodality: the mean |n_q . x| of the
  cloud's PCA normals there (1: the surface faces the pad; a side that the camera does not see
  shows the top edge, about 0, for every rotation alike);

    score(theta) = mean(a_+, a_-) + depth_weight * d / d_max - prior_weight * |theta| / window

for rotations whose fingers descend at least ``min_depth_m`` with points on both sides of the
grasp axis; a candidate where no rotation qualifies keeps the network's r. Everything is
vectorised over (rotation, candidate-neighbour pairs) with one k-d tree query: the neighbours
of each candidate within the cylinder the fingers sweep are found once, their in-plane
coordinates (u, v) and normals rotated for all angles at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.approach import TIP_MARGIN_M
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.geometry.normals import pca_normals
from graspnet2.inference.errors import InferenceConfigError
from graspnet2.validation import checked, frozen_config


@frozen_config(InferenceConfigError, prefix="RotationRefineConfig.", types=True)
class RotationRefineConfig:
    """The local search of r about n (metres, degrees).

    Attributes:
        window_deg: rotations of the network's r within +-window (90: every rotation).
        step_deg: spacing of the tried rotations (0 is always tried).
        max_points: the score uses a seeded random subset of at most this many points of the
            geometry cloud (speed; None: all).
        normal_radius_m: radius of the PCA normals of those points (fitted on the full geometry
            cloud).
        contact_band_m: the contact patch on a side: region points within this of its outermost
            point along the closing axis.
        min_depth_m: a rotation qualifies when the fingers descend at least this far past p.
        depth_weight: weight of d / d_max in the score.
        prior_weight: penalty of a rotation by the full window (keeps the network's r on ties).
        min_gain: replace the network's r only when the best score beats its own by this much.
        fine_search: after the rotations ``step_deg`` apart, try half a step either side of
            the best one.
    """

    window_deg: float = checked(90.0, ge=0, le=90)
    step_deg: float = checked(15.0, gt=0, le=90)
    max_points: int | None = checked(2048, ge=16)
    normal_radius_m: float = checked(0.005, gt=0, lt=0.1, unit="m")
    contact_band_m: float = checked(0.003, ge=0)
    min_depth_m: float = checked(0.01, ge=0)
    depth_weight: float = checked(0.5, ge=0)
    prior_weight: float = checked(0.2, ge=0)
    min_gain: float = checked(0.0, ge=0)
    fine_search: bool = True

    def angles_rad(self) -> np.ndarray:
        """The tried rotations, radians, 0 first: 0, +-step, +-2 step, ... within the window."""
        count = int(math.floor(self.window_deg / self.step_deg + 1e-9))
        steps = np.arange(1, count + 1) * self.step_deg
        if self.window_deg >= 90 and count and math.isclose(steps[-1], 90.0):
            steps = steps[:-1]  # +90 and -90 are one grasp; keep -90 only
            degrees = np.concatenate([[0.0], np.stack([steps, -steps], 1).ravel(), [-90.0]])
        else:
            degrees = np.concatenate([[0.0], np.stack([steps, -steps], 1).ravel()])
        return np.radians(degrees)


class RefinedOpenings(NamedTuple):
    """The result of :func:`refine_openings`.

    Attributes:
        opening: (K, 3) unit opening vectors, orthogonal to n.
        angle_rad: (K,) the chosen rotation of the network's r about the approach axis.
        score: (K,) the chosen rotation's score (-inf where none qualified).
        qualified: (K,) bool: some rotation qualified (else r is unchanged).
    """

    opening: np.ndarray
    angle_rad: np.ndarray
    score: np.ndarray
    qualified: np.ndarray


class RefineCloud:
    """The cloud the refinement scores against: a subset with PCA normals and a k-d tree.

    Args:
        points: (M, 3) geometry cloud, metres.
        config: the refinement settings (subset size, normal radius).
        seed: seeds the subset.
        tree: a k-d tree of ``points`` when one exists already (the normals are fitted on it).
    """

    def __init__(
        self,
        points: np.ndarray,
        config: RotationRefineConfig,
        seed: int = 0,
        tree: cKDTree | None = None,
    ) -> None:
        pts = np.ascontiguousarray(points, dtype=np.float64)
        limit = config.max_points
        if limit is not None and len(pts) > limit:
            rng = np.random.default_rng([int(seed), 2])
            sub = pts[np.sort(rng.choice(len(pts), size=int(limit), replace=False))]
        else:
            sub = pts
        self.points = sub
        if len(sub):
            full_tree = tree if tree is not None else cKDTree(pts)
            normals, valid = pca_normals(full_tree, pts, sub, config.normal_radius_m)
            self.normals = np.where(valid[:, None], normals, 0.0)  # an edge: no contact vote
            self.tree = cKDTree(sub)
        else:
            self.normals = np.zeros((0, 3))
            self.tree = None
        # per-axis float32 copies for the pair arithmetic
        self.points32 = [np.ascontiguousarray(sub[:, i], dtype=np.float32) for i in range(3)]
        self.normals32 = [
            np.ascontiguousarray(self.normals[:, i], dtype=np.float32) for i in range(3)
        ]


def refine_openings(
    cloud: RefineCloud,
    points: np.ndarray,
    approach: np.ndarray,
    opening: np.ndarray,
    gripper: GripperSpec,
    config: RotationRefineConfig,
    *,
    d_max_m: float = 0.04,
    reach_above_m: float = 0.01,
    clearance_m: float = 0.0,
) -> RefinedOpenings:
    """Rotate each r about its n to the best-scored rotation within the window (module doc).

    Args:
        cloud: the observed cloud with normals.
        points: (K, 3) grasp points p, metres.
        approach: (K, 3) unit outward normals n.
        opening: (K, 3) unit opening vectors r, orthogonal to n (the network's).
        gripper: the gripper.
        config: the search and the score.
        d_max_m: eq. 4's cap d_max on the approach distance, metres (``ApproachConfig``).
        reach_above_m: how far before p, against the approach, obstacles count, metres.
        clearance_m: the gripper stops this far before the first touch, metres.

    Returns:
        :class:`RefinedOpenings`; r unchanged where no rotation qualified.
    """
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(approach, dtype=np.float64)
    r = np.asarray(opening, dtype=np.float64)
    K = len(p)
    keep = RefinedOpenings(r.copy(), np.zeros(K), np.full(K, -np.inf), np.zeros(K, dtype=bool))
    if K == 0 or cloud.tree is None or config.window_deg == 0:
        return keep
    y = -np.cross(n, r)  # the grasp frame's y = z x x with z = -n, x = r
    cylinder = _SweptCylinder.of(gripper, d_max_m, reach_above_m, clearance_m)
    ci, qi = _ball_pairs(cloud.tree, p, n, cylinder)
    pairs = _cylinder_pairs(cloud, ci, qi, (p, n, r, y), cylinder)
    if pairs is None:
        return keep
    score_at = _RotationScorer(pairs, gripper, config, d_max_m, clearance_m)
    coarse = config.angles_rad()
    theta, best_score, own = _coarse_search(score_at, coarse)
    if config.fine_search and len(coarse) > 1:
        theta, best_score = _fine_search(score_at, theta, best_score, config)
    better = np.isfinite(best_score) & ~(best_score <= own + config.min_gain)
    theta = np.where(better, theta, 0.0)
    return _apply_rotations(
        keep, pairs.cand, r, y, theta, np.where(better, best_score, own), np.isfinite(best_score)
    )


@dataclass(frozen=True)
class _SweptCylinder:
    """The cylinder about each candidate's approach axis that the fingers sweep (metres).

    Attributes:
        radius_xy: its radius in the grasp plane (the fingers' outer corners).
        h_lo, h_hi: its extent in depth h below p along the approach.
    """

    radius_xy: float
    h_lo: float
    h_hi: float

    @classmethod
    def of(
        cls, gripper: GripperSpec, d_max_m: float, reach_above_m: float, clearance_m: float
    ) -> _SweptCylinder:
        """The cylinder of ``gripper`` for eq. 4's settings."""
        outer = 0.5 * gripper.max_opening_m + gripper.finger_thickness_m
        half_y = 0.5 * gripper.finger_width_m
        h_lo, h_hi = -reach_above_m, d_max_m + clearance_m
        return cls(math.hypot(outer, half_y), h_lo, h_hi)


@dataclass(frozen=True)
class _Pairs:
    """Candidate-neighbour pairs (P,) in the swept cylinder, sorted by candidate (float32).

    Attributes:
        u, v: in-plane coordinates along (r, y), metres.
        h: depth below p along the approach, metres.
        nu, nv: the neighbour's normal components along (r, y).
        group: (P,) each pair's candidate as an index into ``cand``.
        cand: (C,) the candidates with neighbours, indices into the K candidates.
    """

    u: np.ndarray
    v: np.ndarray
    h: np.ndarray
    nu: np.ndarray
    nv: np.ndarray
    group: np.ndarray
    cand: np.ndarray


def _ball_pairs(
    tree: cKDTree, p: np.ndarray, n: np.ndarray, cylinder: _SweptCylinder
) -> tuple[np.ndarray, np.ndarray]:
    """(candidate, cloud point) index pairs within a ball around each candidate's cylinder."""
    # one ball per candidate around the swept cylinder (rho <= radius_xy, h in [h_lo, h_hi])
    h_lo, h_hi = cylinder.h_lo, cylinder.h_hi
    h_mid, h_half = 0.5 * (h_lo + h_hi), 0.5 * (h_hi - h_lo)
    centres = p - h_mid * n
    pairs = cKDTree(centres).sparse_distance_matrix(
        tree, math.hypot(cylinder.radius_xy, h_half), output_type="ndarray"
    )
    return pairs["i"], pairs["j"]


def _cylinder_pairs(
    cloud: RefineCloud,
    ci: np.ndarray,
    qi: np.ndarray,
    frame: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    cylinder: _SweptCylinder,
) -> _Pairs | None:
    """The ball pairs inside the cylinder, in grasp-plane coordinates; None when there are none."""
    K = len(frame[0])
    # per-axis float32 arithmetic: a tenth of a micrometre at these offsets, half the traffic
    q32 = cloud.points32
    p32, n32, r32, y32 = (a.astype(np.float32) for a in frame)
    rel = [q32[i][qi] - p32[:, i][ci] for i in range(3)]
    h = -(rel[0] * n32[:, 0][ci] + rel[1] * n32[:, 1][ci] + rel[2] * n32[:, 2][ci])
    near = np.flatnonzero((h >= cylinder.h_lo) & (h <= cylinder.h_hi))
    ci, qi, h = ci[near], qi[near], h[near]
    rel = [a[near] for a in rel]
    u = rel[0] * r32[:, 0][ci] + rel[1] * r32[:, 1][ci] + rel[2] * r32[:, 2][ci]
    v = rel[0] * y32[:, 0][ci] + rel[1] * y32[:, 1][ci] + rel[2] * y32[:, 2][ci]
    inside = np.flatnonzero(u * u + v * v <= cylinder.radius_xy * cylinder.radius_xy)
    # a stable radix sort by candidate (small integer keys)
    key = ci[inside].astype(np.int16 if K < 2**15 else np.int32)
    order = inside[np.argsort(key, kind="stable")]
    ci, qi, h, u, v = (a[order] for a in (ci, qi, h, u, v))
    if not len(ci):
        return None
    nq = cloud.normals32
    nu = nq[0][qi] * r32[:, 0][ci] + nq[1][qi] * r32[:, 1][ci] + nq[2][qi] * r32[:, 2][ci]
    nv = nq[0][qi] * y32[:, 0][ci] + nq[1][qi] * y32[:, 1][ci] + nq[2][qi] * y32[:, 2][ci]
    # candidates with neighbours; ci is sorted, so each one's pairs are contiguous
    first = np.flatnonzero(np.diff(ci, prepend=-1))
    group = np.repeat(np.arange(len(first)), np.diff(np.append(first, len(ci))))
    return _Pairs(u, v, h, nu, nv, group, ci[first])


@dataclass(frozen=True)
class _RotationScorer:
    """The score of rotating each candidate's r about n, the prior included (module doc)."""

    pairs: _Pairs
    gripper: GripperSpec
    config: RotationRefineConfig
    d_max_m: float
    clearance_m: float

    def __call__(self, theta: np.ndarray | float) -> np.ndarray:
        """(C,) scores of rotating each candidate's r by theta (scalar or (C,)) radians."""
        pairs, config = self.pairs, self.config
        window = max(np.radians(config.window_deg), 1e-9)
        c: np.ndarray | np.float32
        s: np.ndarray | np.float32
        if np.ndim(theta):
            c = np.cos(theta).astype(np.float32)[pairs.group]
            s = np.sin(theta).astype(np.float32)[pairs.group]
        else:  # one rotation for all: scalars, no per-pair gathers
            c, s = np.float32(math.cos(theta)), np.float32(math.sin(theta))
        value = _score(
            pairs.u,
            pairs.v,
            pairs.h,
            pairs.nu,
            pairs.nv,
            c,
            s,
            pairs.group,
            len(pairs.cand),
            self.gripper,
            config,
            self.d_max_m,
            self.clearance_m,
        )
        wrapped = np.abs((theta + 0.5 * np.pi) % np.pi - 0.5 * np.pi)
        return value - config.prior_weight * np.minimum(wrapped / window, 1.0)


def _coarse_search(
    score_at: _RotationScorer, coarse: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, score) of the best of the ``coarse`` rotations, and the network r's score."""
    score = np.stack([score_at(float(t)) for t in coarse])  # (A, C), angle 0 first
    best = np.argmax(score, axis=0)
    own = score[0]  # the network's r
    return coarse[best], score[best, np.arange(score.shape[1])], own


def _fine_search(
    score_at: _RotationScorer,
    theta: np.ndarray,
    best_score: np.ndarray,
    config: RotationRefineConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """(theta, score) after trying half a step either side of the best coarse rotation."""
    for offset in (-0.5, 0.5):  # half a step either side of the best coarse rotation
        trial = theta + offset * np.radians(config.step_deg)
        wrapped = np.abs((trial + 0.5 * np.pi) % np.pi - 0.5 * np.pi)
        inside = wrapped <= np.radians(config.window_deg) + 1e-9
        value = np.where(inside, score_at(trial), -np.inf)
        gain = value > best_score
        theta = np.where(gain, trial, theta)
        best_score = np.where(gain, value, best_score)
    return theta, best_score


def _apply_rotations(
    keep: RefinedOpenings,
    cand: np.ndarray,
    r: np.ndarray,
    y: np.ndarray,
    theta: np.ndarray,
    score: np.ndarray,
    qualified: np.ndarray,
) -> RefinedOpenings:
    """``keep`` with the candidates ``cand`` rotated by theta about n and their scores."""
    out_r, out_theta = keep.opening, keep.angle_rad
    cr, sr = np.cos(theta)[:, None], np.sin(theta)[:, None]
    out_r[cand] = cr * r[cand] + sr * y[cand]
    out_r[cand] /= np.linalg.norm(out_r[cand], axis=1, keepdims=True)
    out_theta[cand] = theta
    out_score = keep.score
    out_score[cand] = score
    out_qualified = keep.qualified
    out_qualified[cand] = qualified
    return RefinedOpenings(out_r, out_theta, out_score, out_qualified)


def _score(
    u: np.ndarray,
    v: np.ndarray,
    h: np.ndarray,
    nu: np.ndarray,
    nv: np.ndarray,
    c: np.ndarray | np.float32,
    s: np.ndarray | np.float32,
    group: np.ndarray,
    C: int,
    gripper: GripperSpec,
    config: RotationRefineConfig,
    d_max_m: float,
    clearance_m: float,
) -> np.ndarray:
    """The module docstring's score without the prior, per candidate (C,); -inf unqualified.

    Pairs (P,) sorted by ``group``: in-plane coordinates (u, v) along (r, y), depth h below p
    along the approach, normal components (nu, nv); c, s (P,) the cosine and sine of each
    pair's candidate's rotation, or scalars for one rotation of all candidates.
    """
    half_w = 0.5 * gripper.max_opening_m
    outer = half_w + gripper.finger_thickness_m
    half_y = 0.5 * gripper.finger_width_m
    L = gripper.finger_length_m
    # only the pairs within the fingers' strip |y| <= finger width / 2 matter
    strip = np.flatnonzero(np.abs(v * c - u * s) <= half_y)
    g = group[strip]
    starts = np.searchsorted(g, np.arange(C))
    present = np.bincount(g, minlength=C) > 0
    cs, ss = (
        (c[strip], s[strip]) if isinstance(c, np.ndarray) and isinstance(s, np.ndarray) else (c, s)
    )
    x = u[strip] * cs + v[strip] * ss
    hs = h[strip]
    ax = np.abs(x)
    finger = (ax >= half_w) & (ax <= outer)
    d_finger = _group_reduce(np.minimum, np.where(finger, hs, np.inf), starts, present, np.inf)
    depth = np.minimum(d_finger - clearance_m, d_max_m)
    d_pair = depth[g].astype(np.float32)
    region = (ax < half_w) & (hs >= d_pair - L) & (hs <= d_pair - TIP_MARGIN_M)
    x_hi = _group_reduce(np.maximum, np.where(region, x, -np.inf), starts, present, -np.inf)
    x_lo = _group_reduce(np.minimum, np.where(region, x, np.inf), starts, present, np.inf)
    n_x = np.abs(nu[strip] * cs + nv[strip] * ss)
    band = config.contact_band_m
    a_pos = _group_mean(n_x, region & (x >= x_hi[g] - band), g, C)
    a_neg = _group_mean(n_x, region & (x <= x_lo[g] + band), g, C)
    qualified = (depth >= config.min_depth_m) & (x_hi > 0) & (x_lo < 0)
    value = 0.5 * (a_pos + a_neg) + config.depth_weight * depth / d_max_m
    return np.where(qualified, value, -np.inf)


def _group_reduce(
    ufunc: np.ufunc, values: np.ndarray, starts: np.ndarray, present: np.ndarray, empty: float
) -> np.ndarray:
    """``ufunc.reduceat`` over groups sorted by index (starts (C,)), ``empty`` for empty groups."""
    if not len(values):
        return np.full(len(starts), empty)
    out = ufunc.reduceat(values, np.minimum(starts, len(values) - 1))
    return np.where(present, out, empty)


def _group_mean(values: np.ndarray, mask: np.ndarray, group: np.ndarray, C: int) -> np.ndarray:
    """Per-group mean of ``values`` where ``mask`` -> (C,); 0 for an empty group."""
    idx = np.flatnonzero(mask)
    g = group[idx]
    total = np.bincount(g, weights=values[idx], minlength=C)
    count = np.bincount(g, minlength=C)
    return total / np.maximum(count, 1)
