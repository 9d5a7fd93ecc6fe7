"""Eq. 4's approach distance, the opening width and gripper collisions, against the observed cloud.

All three are "which cloud points lie in this box of the grasp frame" questions, asked for many
grasps at once (:meth:`CloudIndex.points_in_boxes`). The k-d tree of the cloud answers them
without an all-pairs test: each box is covered by a grid of balls of about ``cell_m`` a side,
every grasp's balls are queried in one ``sparse_distance_matrix`` call, and the candidate points
are then tested exactly in each grasp's frame. The result is exact (the balls only pre-select);
``cell_m`` trades the number of balls against the number of candidates. Eq. 4 and the width
need only an extreme point per grasp, so they sweep their region in slabs (of d, or of |x|) from
the extreme inwards and drop a grasp at its first non-empty slab: the points behind it are never
collected. ``method="dense"`` tests every (grasp, point) pair instead: the reference in tests and
the naive benchmark baseline.

Approach distance (paper eq. 4). In the grasp frame at d = 0 (origin at the grasp point p,
x = r, z = -n, ``geometry/gripper.py``), a cloud point's z is its depth below p along the
approach. The open gripper, swept in along z, first touches a point of box b's footprint (its
x-y extent) when ``d = z - z_lead(b)``, where ``z_lead`` is the box's leading face (0 for the
fingers, -finger_length for the palm). So

    d_deepest = min over boxes b, over points in b's footprint, of z - z_lead(b)
    d         = min(d_deepest - clearance, d_max)                          (eq. 4)

For the fingers this is the paper's "minimum distance between p and the points under the
fingers along n"; the palm only matters for points more than finger_length - d_max above p.
An empty footprint (fingers over a gap) gives d = d_max.

Only obstacles that would stop the gripper between ``reach_above_m`` before p and d_max past it
are looked for: a box's query region is z in [z_lead - reach_above, z_lead + d_max]. A
continuous surface rising higher than that inside a footprint is still found (its lower part
lies in the region), so d < 0 still flags the grasp as blocked; an isolated overhang more than
``reach_above_m`` above p is not seen.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.exceptions import InferenceConfigError, InferenceError
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.validation import checked, frozen_config

#: Slack of the box tests, metres: absorbs float rounding of points lying on a box face.
BOX_TOLERANCE_M = 1e-9
#: Frames per chunk of the dense reference (chunk x points x 3 float64 in memory).
_DENSE_CHUNK = 64
#: The width ignores points this close to the fingertip plane (the surface the tips rest on).
TIP_MARGIN_M = 0.002
#: Most balls used to cover one query box (the cells grow beyond it).
MAX_BALLS = 64


@frozen_config(InferenceConfigError, prefix="ApproachConfig.", types=True, coerce=True)
class ApproachConfig:
    """Eq. 4 and the geometric tests against the cloud (metres).

    Attributes:
        d_max_m: the cap d_max of eq. 4 (paper: 40 mm).
        reach_above_m: how far before p (against the approach) obstacles are looked for; see the
            module docstring.
        clearance_m: the gripper stops this far before the first touch (0: eq. 4 as written).
        margin_m: the finger and palm footprints are inflated by this much when looking for
            points under them (0: the exact boxes).
        cell_m: side of the ball grid that pre-selects candidate points, and thickness of the
            sweep slabs (speed only: the results do not depend on it).
    """

    d_max_m: float = checked(0.040, gt=0, unit="m", implausible_above=0.5)
    reach_above_m: float = checked(0.010, ge=0, unit="m")
    clearance_m: float = checked(0.0, ge=0, unit="m")
    margin_m: float = checked(0.0, ge=0, unit="m")
    cell_m: float = checked(0.020, gt=0, unit="m")


class BoxHits(NamedTuple):
    """Cloud points found inside a box of some frames.

    Attributes:
        frame: (P,) int64 index of the frame (grasp).
        point: (P,) int64 row of the point in the cloud.
        local: (P, 3) float64 the point in that frame, metres.

    A (frame, point) pair may appear more than once (the pre-selecting balls overlap); min, max
    and any over hits are unaffected.
    """

    frame: np.ndarray
    point: np.ndarray
    local: np.ndarray


def _empty_hits() -> BoxHits:
    return BoxHits(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))


class CloudIndex:
    """An observed cloud, ready for box queries in many frames at once.

    Args:
        points: (M, 3) cloud, metres (any frame; the query frames are expressed in it).
        method: ``"kdtree"`` (ball-grid pre-selection on a k-d tree, the default) or
            ``"dense"`` (test every point against every frame; the reference).

    Raises:
        InferenceError: on a malformed cloud or an unknown method.
    """

    def __init__(self, points: np.ndarray, method: str = "kdtree") -> None:
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InferenceError(f"the cloud must have shape (M, 3), got {pts.shape}")
        if method not in ("kdtree", "dense"):
            raise InferenceError(f"unknown CloudIndex method {method!r}; use 'kdtree' or 'dense'")
        self.points = pts
        self._axes = [np.ascontiguousarray(pts[:, i]) for i in range(3)]
        self.method = method
        self.tree = cKDTree(pts) if (method == "kdtree" and len(pts)) else None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def points_in_boxes(
        self,
        T_cloud_frame: np.ndarray,
        boxes: list[tuple[np.ndarray, np.ndarray]],
        *,
        cell_m: float = 0.02,
        strict: bool = False,
    ) -> list[BoxHits]:
        """The cloud points inside each of several axis-aligned boxes of each frame.

        All boxes are answered by one k-d tree query (their balls together), so asking for
        several boxes at once is cheaper than one call per box.

        Args:
            T_cloud_frame: (K, 4, 4) poses of the frames in the cloud's frame.
            boxes: (lo (3,), hi (3,)) corners of each box in the frame, metres; a box with
                hi < lo on some axis is empty.
            cell_m: ball-grid cell of the k-d tree pre-selection.
            strict: points must lie strictly inside (by more than BOX_TOLERANCE_M); otherwise
                points on the faces (within BOX_TOLERANCE_M) count too.

        Returns:
            One :class:`BoxHits` per box, in order.
        """
        T = np.asarray(T_cloud_frame, dtype=np.float64)
        bounds = [(np.asarray(lo, np.float64), np.asarray(hi, np.float64)) for lo, hi in boxes]
        live = [i for i, (lo, hi) in enumerate(bounds) if np.all(hi >= lo)]
        out = [_empty_hits() for _ in bounds]
        if len(T) == 0 or len(self) == 0 or not live:
            return out
        if self.method == "dense":
            frame, point, local = self._dense_candidates(T, [bounds[i] for i in live])
        else:
            frame, point, local = self._tree_candidates(T, [bounds[i] for i in live], cell_m)
        tol = -BOX_TOLERANCE_M if strict else BOX_TOLERANCE_M
        for i in live:
            lo, hi = bounds[i][0] - tol, bounds[i][1] + tol
            if strict:
                inside = (local[0] > lo[0]) & (local[0] < hi[0])
                inside &= (local[1] > lo[1]) & (local[1] < hi[1])
                inside &= (local[2] > lo[2]) & (local[2] < hi[2])
            else:
                inside = (local[0] >= lo[0]) & (local[0] <= hi[0])
                inside &= (local[1] >= lo[1]) & (local[1] <= hi[1])
                inside &= (local[2] >= lo[2]) & (local[2] <= hi[2])
            out[i] = BoxHits(
                frame[inside], point[inside], np.stack([axis[inside] for axis in local], axis=1)
            )
        return out

    def points_in_box(
        self,
        T_cloud_frame: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        *,
        cell_m: float = 0.02,
        strict: bool = False,
    ) -> BoxHits:
        """:meth:`points_in_boxes` for one box [lo, hi]."""
        return self.points_in_boxes(T_cloud_frame, [(lo, hi)], cell_m=cell_m, strict=strict)[0]

    def _tree_candidates(
        self, T: np.ndarray, bounds: list[tuple[np.ndarray, np.ndarray]], cell_m: float
    ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        covers = [ball_cover(lo, hi, cell_m) for lo, hi in bounds]
        centres = np.concatenate([c for c, _ in covers])
        radius = max(r for _, r in covers)
        R, t = T[:, :3, :3], T[:, :3, 3]
        balls = (centres @ R.transpose(0, 2, 1) + t[:, None, :]).reshape(-1, 3)
        tree = cKDTree(balls, balanced_tree=False, compact_nodes=False)  # built once, used once
        pairs = tree.sparse_distance_matrix(self.tree, radius, output_type="ndarray")
        frame = pairs["i"].astype(np.int64) // len(centres)
        point = pairs["j"].astype(np.int64)
        rel = [np.take(self._axes[i], point) - np.take(t[:, i], frame) for i in range(3)]
        rot = [[np.take(R[:, i, k], frame) for k in range(3)] for i in range(3)]
        return frame, point, _rotate_back(rel, rot)

    def _dense_candidates(
        self, T: np.ndarray, bounds: list[tuple[np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        lo = np.min([b[0] for b in bounds], axis=0) - 2 * BOX_TOLERANCE_M
        hi = np.max([b[1] for b in bounds], axis=0) + 2 * BOX_TOLERANCE_M
        frames, points, locals_ = [], [], []
        for start in range(0, len(T), _DENSE_CHUNK):
            chunk = T[start : start + _DENSE_CHUNK]
            R, t = chunk[:, :3, :3], chunk[:, :3, 3]
            rel = [self._axes[i][None, :] - t[:, i, None] for i in range(3)]  # (k, M) each
            rot = [[R[:, i, k, None] for k in range(3)] for i in range(3)]
            local = _rotate_back(rel, rot)
            near = (local[0] >= lo[0]) & (local[0] <= hi[0]) & (local[1] >= lo[1])
            near &= (local[1] <= hi[1]) & (local[2] >= lo[2]) & (local[2] <= hi[2])
            f, p = np.nonzero(near)
            frames.append(f + start)
            points.append(p)
            locals_.append([axis[f, p] for axis in local])
        return (
            np.concatenate(frames),
            np.concatenate(points),
            [np.concatenate([loc[k] for loc in locals_]) for k in range(3)],
        )


def _rotate_back(rel: list[np.ndarray], rot: list[list[np.ndarray]]) -> list[np.ndarray]:
    """``R^T rel`` per axis, written out elementwise so that the k-d tree and the dense path
    compute bit-identical coordinates (rot[i][k] = R[i, k], any broadcastable shapes).
    """
    return [rel[0] * rot[0][k] + rel[1] * rot[1][k] + rel[2] * rot[2][k] for k in range(3)]


def ball_cover(
    lo: np.ndarray, hi: np.ndarray, cell_m: float, max_balls: int = MAX_BALLS
) -> tuple[np.ndarray, float]:
    """Centres (m, 3) and common radius of balls that together cover the box [lo, hi].

    The box is split into equal sub-boxes of about ``cell_m`` a side (coarser when that would
    need more than ``max_balls``); each ball circumscribes one sub-box.
    """
    extent = np.maximum(hi - lo, 0.0)
    cell = float(cell_m)
    while True:
        counts = np.maximum(1, np.ceil(extent / cell - 1e-9).astype(np.int64))
        if int(np.prod(counts)) <= max_balls:
            break
        cell *= 1.25
    sub = extent / counts
    axes = [lo[i] + sub[i] * (np.arange(counts[i]) + 0.5) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, 0.5 * float(np.linalg.norm(sub)) + 2.0 * BOX_TOLERANCE_M


def _slab_edges(lo: float, hi: float, thickness: float) -> np.ndarray:
    """Edges lo = e_0 < e_1 < ... = hi of slabs about ``thickness`` thick (one slab if hi <= lo)."""
    count = max(1, int(math.ceil((hi - lo) / thickness - 1e-9)))
    return np.linspace(lo, hi, count + 1)


def grasp_frames(
    points: np.ndarray, approach: np.ndarray, opening: np.ndarray, depth: np.ndarray | float = 0.0
) -> np.ndarray:
    """(K, 4, 4) grasp poses (geometry.grasp convention) of unit, orthogonal (n, r) at depth d."""
    p = np.asarray(points, dtype=np.float64)
    d = np.broadcast_to(np.asarray(depth, dtype=np.float64), (len(p),))
    return GraspBatch(
        p, np.asarray(approach, np.float64), np.asarray(opening, np.float64), d
    ).poses()


def sweep_regions(
    gripper: GripperSpec, config: ApproachConfig
) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """The query boxes of eq. 4 in the grasp frame at d = 0: (name, lo, hi, z_lead) per box.

    Each is the box's footprint (inflated by ``margin_m``) over z in
    [z_lead - reach_above, z_lead + d_max + clearance]: points deeper than that cannot lower d
    below d_max.
    """
    regions = []
    m = config.margin_m
    for box in gripper.boxes():
        bounds = box.bounds_grasp()
        z_lead = float(bounds[1, 2])
        lo = np.array([bounds[0, 0] - m, bounds[0, 1] - m, z_lead - config.reach_above_m])
        hi = np.array(
            [bounds[1, 0] + m, bounds[1, 1] + m, z_lead + config.d_max_m + config.clearance_m]
        )
        regions.append((box.name, lo, hi, z_lead))
    return regions


def deepest_approach(
    index: CloudIndex,
    points: np.ndarray,
    approach: np.ndarray,
    opening: np.ndarray,
    gripper: GripperSpec,
    config: ApproachConfig,
) -> np.ndarray:
    """d_deepest of eq. 4 per grasp: how far past p the open gripper can go before it touches
    the cloud (see the module docstring).

    Args:
        index: the observed cloud.
        points: (K, 3) grasp points p, metres, in the cloud's frame.
        approach: (K, 3) unit outward normals n.
        opening: (K, 3) unit opening vectors r, orthogonal to n.
        gripper: the gripper, swept fully open.
        config: d_max, reach and footprint margin.

    Returns:
        (K,) metres; +inf where nothing lies in any footprint within reach (also past d_max:
        such points are not looked for).
    """
    K = len(points)
    deepest = np.full(K, np.inf)
    if K == 0:
        return deepest
    T0 = grasp_frames(points, approach, opening, 0.0)
    regions = sweep_regions(gripper, config)
    bottom = -config.reach_above_m
    top = config.d_max_m + config.clearance_m
    # the dense reference tests every pair anyway: one slab
    thickness = config.cell_m if index.method == "kdtree" else top - bottom
    edges = _slab_edges(bottom, top, thickness)
    active = np.arange(K)
    for d0, d1 in zip(edges[:-1], edges[1:], strict=True):
        if not len(active):
            break
        boxes = []
        for _, lo, hi, z_lead in regions:
            lo_s, hi_s = lo.copy(), hi.copy()
            lo_s[2], hi_s[2] = d0 + z_lead, d1 + z_lead
            boxes.append((lo_s, hi_s))
        best = np.full(len(active), np.inf)
        all_hits = index.points_in_boxes(T0[active], boxes, cell_m=config.cell_m)
        for hits, (_, _, _, z_lead) in zip(all_hits, regions, strict=True):
            if len(hits.frame):
                np.minimum.at(best, hits.frame, hits.local[:, 2] - z_lead)
        found = np.isfinite(best)
        deepest[active[found]] = best[found]
        active = active[~found]
    return deepest


def approach_distance(
    index: CloudIndex,
    points: np.ndarray,
    approach: np.ndarray,
    opening: np.ndarray,
    gripper: GripperSpec,
    config: ApproachConfig,
) -> np.ndarray:
    """The approach distance d of eq. 4: ``min(d_deepest - clearance, d_max)``.

    Arguments as :func:`deepest_approach`. Returns (K,) metres; negative where the gripper
    touches the cloud before its fingertips reach p.
    """
    deepest = deepest_approach(index, points, approach, opening, gripper, config)
    return np.minimum(deepest - config.clearance_m, config.d_max_m)


def opening_width(
    index: CloudIndex,
    T_cloud_grasp: np.ndarray,
    gripper: GripperSpec,
    cell_m: float = 0.02,
    tip_margin_m: float = TIP_MARGIN_M,
) -> np.ndarray:
    """The finger separation that just encloses the cloud between the fingers.

    The points between the open fingers at the grasp pose (|x| < opening / 2, |y| within the
    finger width, z from the palm to ``tip_margin_m`` short of the fingertips, so that the
    surface the fingertips stand on does not count) are measured along the opening axis r from
    the grasp axis: the width is ``2 max |x|`` (the symmetric closing stroke stops there),
    clipped to [0, max opening]; the maximum opening where no point lies between them.

    Args:
        index: the observed cloud.
        T_cloud_grasp: (K, 4, 4) grasp poses at their approach distance.
        gripper: the gripper.
        cell_m: ball-grid cell of the pre-selection.
        tip_margin_m: points closer than this to the fingertip plane are not between the
            fingers.

    Returns:
        (K,) metres.
    """
    w = gripper.max_opening_m
    half_w, half_y, L = 0.5 * w, 0.5 * gripper.finger_width_m, gripper.finger_length_m
    T = np.asarray(T_cloud_grasp, dtype=np.float64)
    half = np.full(len(T), -1.0)
    thickness = cell_m if index.method == "kdtree" else half_w
    edges = _slab_edges(0.0, half_w, thickness)[::-1]  # from the fingers inwards
    active = np.arange(len(T))
    for x1, x0 in zip(edges[:-1], edges[1:], strict=True):
        if not len(active):
            break
        best = np.full(len(active), -1.0)
        boxes = [
            (np.array([x0, -half_y, -L]), np.array([x1, half_y, -tip_margin_m])),
            (np.array([-x1, -half_y, -L]), np.array([-x0, half_y, -tip_margin_m])),
        ]
        for hits in index.points_in_boxes(T[active], boxes, cell_m=cell_m):
            if len(hits.frame):
                np.maximum.at(best, hits.frame, np.abs(hits.local[:, 0]))
        found = best >= 0
        half[active[found]] = best[found]
        active = active[~found]
    return np.where(half < 0, w, np.clip(2.0 * half, 0.0, w))


def collides(
    index: CloudIndex,
    T_cloud_grasp: np.ndarray,
    gripper: GripperSpec,
    margin_m: float = 0.0,
    cell_m: float = 0.02,
) -> np.ndarray:
    """Whether any cloud point lies strictly inside a box of the open gripper at each pose.

    Args:
        index: the observed cloud.
        T_cloud_grasp: (K, 4, 4) grasp poses.
        gripper: the gripper (fully open).
        margin_m: inflate every box by this much (>= 0, metres).
        cell_m: ball-grid cell of the pre-selection.

    Returns:
        (K,) bool. Points on a box face (e.g. a fingertip resting on the surface at
        d = d_deepest) do not count.
    """
    if margin_m < 0 or not math.isfinite(margin_m):
        raise InferenceConfigError(f"collision margin must be >= 0 m, got {margin_m}")
    T = np.asarray(T_cloud_grasp, dtype=np.float64)
    hit = np.zeros(len(T), dtype=bool)
    boxes = [
        (b.bounds_grasp()[0] - margin_m, b.bounds_grasp()[1] + margin_m) for b in gripper.boxes()
    ]
    for hits in index.points_in_boxes(T, boxes, cell_m=cell_m, strict=True):
        hit[hits.frame] = True
    return hit
