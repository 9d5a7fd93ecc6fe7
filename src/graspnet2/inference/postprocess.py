"""From per-point network outputs to grasps: ranking, the cloud's normals, eq. 4, the filters.

The stages 4-10 of ``docs/inference.md`` ("What predict does"), shared by every window of a cloud:
:class:`PointPredictions` holds the network's answer for some points of the input cloud, merged
over windows; :func:`rank_candidates` picks the rows to turn into grasps; :func:`build_grasps`
runs the geometry on them against the observed cloud.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.approach import (
    CloudIndex,
    approach_distance,
    collides,
    grasp_frames,
    opening_width,
)
from graspnet2.geometry.grasp import orthogonalize_opening
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference.normals import refine_normals
from graspnet2.inference.predictor_config import PredictorConfig
from graspnet2.inference.rotation import RefineCloud, refine_openings
from graspnet2.inference.selection import non_maximum_suppression
from graspnet2.inference.support import unseen_below
from graspnet2.inference.workspace import GroundPlane


@dataclass(frozen=True, eq=False)
class PointPredictions:
    """The network's outputs for points of the input cloud (rows aligned; float64).

    Attributes:
        index: (K,) row of each in the input cloud (repeats when a window was resampled with
            repeats).
        score: (K,) predicted quality.
        category_prob: (K,) P_category.
        normal: (K, 3) predicted n (not yet unit).
        rotation: (K, 3) predicted r (``rotation_projected``).
        rotation_confidence: (K,) the network's probability that r is valid
            (``graspnet2.nn.heads.rotation_confidence``; 1 for a regressed r).
        alternative: (K,) int, which of the point's bins r is, by probability: 0 the head's
            own, 1 the next most probable, ... (``inference/alternatives.py``); None: all 0.
    """

    index: np.ndarray
    score: np.ndarray
    category_prob: np.ndarray
    normal: np.ndarray
    rotation: np.ndarray
    rotation_confidence: np.ndarray
    alternative: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.alternative is None:
            object.__setattr__(self, "alternative", np.zeros(len(self.index), dtype=np.int64))

    @classmethod
    def concatenate(cls, parts: list[PointPredictions]) -> PointPredictions:
        """Rows of several windows, in order."""
        if not parts:
            empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
            return cls(*empty, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), None)
        return cls(*(np.concatenate([getattr(p, k) for p in parts]) for k in _FIELDS))

    def rows(self, rows: np.ndarray) -> PointPredictions:
        """A subset of rows."""
        return PointPredictions(*(getattr(self, k)[rows] for k in _FIELDS))

    def __len__(self) -> int:
        return len(self.index)

    def usable(self) -> np.ndarray:
        """(K,) bool: finite outputs whose n is not degenerate and r not parallel to it."""
        finite = (
            np.isfinite(self.score)
            & np.isfinite(self.category_prob)
            & np.isfinite(self.rotation_confidence)
            & np.all(np.isfinite(self.normal), axis=1)
            & np.all(np.isfinite(self.rotation), axis=1)
        )
        n_norm = np.linalg.norm(np.where(finite[:, None], self.normal, 0.0), axis=1)
        cross = np.linalg.norm(np.cross(self.normal, self.rotation), axis=1)
        # rotation_projected is zero where the prediction was parallel to the normal
        return finite & (n_norm > 0.5) & (np.where(finite, cross, 0.0) > 1e-3)


_FIELDS = (
    "index",
    "score",
    "category_prob",
    "normal",
    "rotation",
    "rotation_confidence",
    "alternative",
)


def ranking_key(
    predictions: PointPredictions,
    config: PredictorConfig,
    points_scene: np.ndarray,
    ground: GroundPlane | None,
) -> np.ndarray:
    """(K,) what grasps are ordered by, best first (``config.rank_by``): ``"score"`` (the
    paper's predicted quality), ``"category_prob"``, ``"product"`` (a grasp both likely to
    be one and of high quality) or ``"confidence"`` (category_prob x rotation_confidence: a
    grasp likely to be one with an opening vector likely to be valid), plus
    ``rank_height_weight_per_m`` times the grasp point's height above ``ground`` (None: z = 0;
    the top of a pile first).
    """
    if config.rank_by == "score":
        key = predictions.score
    elif config.rank_by == "category_prob":
        key = predictions.category_prob
    elif config.rank_by == "confidence":
        key = predictions.category_prob * predictions.rotation_confidence
    else:
        key = predictions.score * predictions.category_prob
    if config.rank_height_weight_per_m and len(predictions):
        p = points_scene[predictions.index]
        height = p[:, 2] if ground is None else ground.height(p)
        key = key + config.rank_height_weight_per_m * height
    return key


def rank_candidates(
    predictions: PointPredictions,
    rows: np.ndarray,
    config: PredictorConfig,
    points_scene: np.ndarray,
    ground: GroundPlane | None = None,
) -> PointPredictions:
    """The usable ``rows`` by decreasing :func:`ranking_key`, one per input point (its best),
    at most ``config.max_candidates`` (None: all); each followed by its point's alternative
    bins (``alternative`` > 0, most probable first) among ``rows``.
    """
    rows = rows[predictions.usable()[rows]]
    alternative = predictions.alternative
    assert alternative is not None  # set by __post_init__
    extra = rows[alternative[rows] > 0]
    rows = rows[alternative[rows] == 0]
    key = ranking_key(predictions, config, points_scene, ground)
    rows = rows[np.argsort(-key[rows], kind="stable")]
    # a cloud smaller than num_points is resampled with repeats: one grasp per input point
    _, first = np.unique(predictions.index[rows], return_index=True)
    rows = rows[np.sort(first)][: config.max_candidates]
    if len(extra) and len(rows):
        # the alternatives of the chosen rows, grouped after them: (point rank, bin rank)
        rank = np.full(int(predictions.index.max()) + 1, -1, dtype=np.int64)
        rank[predictions.index[rows]] = np.arange(len(rows))
        extra = extra[rank[predictions.index[extra]] >= 0]
        # a point resampled with repeats has its bins once per repeat: keep one of each
        pairs = np.stack([predictions.index[extra], alternative[extra]], axis=1)
        extra = extra[np.sort(np.unique(pairs, axis=0, return_index=True)[1])]
        both = np.concatenate([rows, extra])
        order = np.lexsort((alternative[both], rank[predictions.index[both]]))
        rows = both[order]
    return predictions.rows(rows)


@dataclass(frozen=True, eq=False)
class BuiltGrasps:
    """Attributes: grasps (scene frame, by score); rotation_ms: time refining r (0 if off);
    approach_ms: n, r and eq. 4 (rotation_ms included); selection_ms: the filters, NMS, width.
    """

    grasps: GraspSet
    rotation_ms: float
    approach_ms: float
    selection_ms: float


def build_grasps(
    candidates: PointPredictions,
    points_scene: np.ndarray,
    index: CloudIndex,
    gripper: GripperSpec,
    config: PredictorConfig,
    ground: GroundPlane | None = None,
) -> BuiltGrasps:
    """Grasps for ranked candidates: unit n and r, the cloud's normals, optional r refinement,
    eq. 4, the depth and collision filters, NMS, the width (stages 4-10).

    Args:
        candidates: from :func:`rank_candidates`.
        points_scene: the input cloud (the grasp points are its rows).
        index: the observed cloud eq. 4, the collisions and the width are measured against.
        gripper: the gripper.
        config: the post-processing settings.
        ground: the ground plane: grasps whose open gripper reaches more than
            ``config.ground_tolerance_m`` below it are dropped (None: the plane z = 0).
    """
    t0 = time.perf_counter()
    n = candidates.normal / np.linalg.norm(candidates.normal, axis=1, keepdims=True)
    r = orthogonalize_opening(n, candidates.rotation) if len(n) else n.copy()
    p = points_scene[candidates.index]
    if config.refine_normals and len(p):
        tree = index.tree if index.tree is not None else cKDTree(index.points)
        n_fit, _ = refine_normals(
            tree, index.points, p, n, config.normal_radius_m, config.normal_max_angle_deg
        )
        # keep the network's n where the fitted one is (nearly) parallel to r
        ok = np.linalg.norm(np.cross(n_fit, r), axis=1) > 1e-3
        n = np.where(ok[:, None], n_fit, n)
        r = orthogonalize_opening(n, r)
    r, rotation_ms = _refined_openings(index, p, n, r, gripper, config)
    ranks = candidates.alternative
    staged = _staged_geometry(index, p, n, r, candidates.index, ranks, gripper, config, ground)
    d, T, passed = staged.depth, staged.frames, staged.passed
    t_geometry = time.perf_counter()
    # eq. 4 counts as the approach, the filters as the selection, as before the staging
    t1 = t_geometry - staged.filter_s
    key = ranking_key(candidates, config, points_scene, ground)
    owner = candidates.index if ranks is not None and np.any(ranks) else None  # alternatives
    selected = _selected(np.flatnonzero(passed), p, n, r, key, config, owner)
    keep = _kept_on_ground(selected, T, index, gripper, config, ground)
    width = opening_width(index, T[keep], gripper, config.approach.cell_m)
    grasps = GraspSet(
        poses=T[keep],
        points=p[keep],
        approach=n[keep],
        opening=r[keep],
        depth=d[keep],
        width=width,
        score=candidates.score[keep],
        category_prob=candidates.category_prob[keep],
        rank_key=key[keep],
        frame="scene",
    )
    t2 = time.perf_counter()
    return BuiltGrasps(grasps, rotation_ms, 1e3 * (t1 - t0), 1e3 * (t2 - t1))


def _refined_openings(
    index: CloudIndex,
    p: np.ndarray,
    n: np.ndarray,
    r: np.ndarray,
    gripper: GripperSpec,
    config: PredictorConfig,
) -> tuple[np.ndarray, float]:
    """The opening vectors after the optional refinement (``refine_rotation``), and its ms."""
    if not (config.refine_rotation and len(p)):
        return r, 0.0
    t_rot = time.perf_counter()
    refine_cloud = RefineCloud(index.points, config.rotation, config.seed, index.tree)
    r = refine_openings(
        refine_cloud,
        p,
        n,
        r,
        gripper,
        config.rotation,
        d_max_m=config.approach.d_max_m,
        reach_above_m=config.approach.reach_above_m,
        clearance_m=config.approach.clearance_m,
    ).opening
    return r, 1e3 * (time.perf_counter() - t_rot)


def _kept_on_ground(
    keep: np.ndarray,
    T: np.ndarray,
    index: CloudIndex,
    gripper: GripperSpec,
    config: PredictorConfig,
    ground: GroundPlane | None,
) -> np.ndarray:
    """``keep`` without the grasps reaching below the ground, those with a fingertip over
    unseen space last when ``demote_unseen_below``.
    """
    # a cloud without ground points under the object cannot stop the fingers at the ground
    keep = keep[~below_ground(T[keep], gripper, ground, config.ground_tolerance_m)]
    if config.demote_unseen_below and len(keep):
        unseen = unseen_below(index.points, T[keep], gripper, ground, config.unseen_below_radius_m)
        keep = np.concatenate([keep[~unseen], keep[unseen]])  # a stable partition
    return keep


def below_ground(
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
    ground: GroundPlane | None,
    tolerance_m: float,
) -> np.ndarray:
    """(K,) whether the open gripper at each pose has a box corner more than ``tolerance_m``
    below the ground plane (None: z = 0).
    """
    if not len(T_scene_grasp):
        return np.zeros(0, dtype=bool)
    corners = np.concatenate(
        [
            np.array([[x, y, z] for x in b[:, 0] for y in b[:, 1] for z in b[:, 2]])
            for b in (box.bounds_grasp() for box in gripper.boxes())
        ]
    )
    scene = np.einsum("kij,cj->kci", T_scene_grasp[:, :3, :3], corners)
    scene = scene + T_scene_grasp[:, None, :3, 3]
    if ground is None:
        height = scene[..., 2]
    else:
        height = ground.height(scene.reshape(-1, 3)).reshape(scene.shape[:2])
    return height.min(axis=1) < -tolerance_m


@dataclass(frozen=True, eq=False)
class StagedGeometry:
    """Eq. 4 and the filters of :func:`_staged_geometry`: depth (K,), frames (K, 4, 4) (identity
    and d = 0 where never tried), passed (K,) bool, and filter_s, the seconds spent in the
    depth, collision and ground filters (the rest is eq. 4 and the frames).
    """

    depth: np.ndarray
    frames: np.ndarray
    passed: np.ndarray
    filter_s: float


def _staged_geometry(
    index: CloudIndex,
    p: np.ndarray,
    n: np.ndarray,
    r: np.ndarray,
    owner: np.ndarray,
    alternative: np.ndarray | None,
    gripper: GripperSpec,
    config: PredictorConfig,
    ground: GroundPlane | None = None,
) -> StagedGeometry:
    """Eq. 4, the grasp frames and the depth and collision filters, one bin rank at a time:
    the head's bins (rank 0) first, then rank j only at points (``owner``) where no earlier
    rank passed, so that alternatives cost only where the head's bin fails. With alternatives
    the ground filter is a stage filter too, so that a bin reaching below the ground makes way
    for the next (with the head's bin alone it runs after NMS, as it always did).
    """
    K = len(p)
    d, T, passed = np.zeros(K), np.tile(np.eye(4), (K, 1, 1)), np.zeros(K, dtype=bool)
    ranks = np.zeros(K, dtype=np.int64) if alternative is None else alternative
    staged_ground = bool(np.any(ranks))
    done = np.zeros(int(owner.max()) + 1 if K else 0, dtype=bool)
    filter_s = 0.0
    for j in np.unique(ranks):
        rows = np.flatnonzero((ranks == j) & ~done[owner])
        if not len(rows):
            continue
        d[rows] = approach_distance(index, p[rows], n[rows], r[rows], gripper, config.approach)
        T[rows] = grasp_frames(p[rows], n[rows], r[rows], d[rows])
        t = time.perf_counter()
        ok = _depth_and_collision(index, T[rows], d[rows], gripper, config)
        if staged_ground and ok.any():
            ok[ok] = ~below_ground(T[rows[ok]], gripper, ground, config.ground_tolerance_m)
        filter_s += time.perf_counter() - t
        passed[rows[ok]] = True
        done[owner[rows[ok]]] = True
    return StagedGeometry(d, T, passed, filter_s)


def _depth_and_collision(
    index: CloudIndex, T: np.ndarray, d: np.ndarray, gripper: GripperSpec, config: PredictorConfig
) -> np.ndarray:
    """(K,) bool: the fingers descend ``min_depth_m`` and the open gripper misses the cloud."""
    ok = np.ones(len(d), dtype=bool)
    if config.min_depth_m is not None:
        ok &= d >= config.min_depth_m
    if config.collision_check and ok.any():
        rows = np.flatnonzero(ok)
        hit = collides(index, T[rows], gripper, config.collision_margin_m, config.approach.cell_m)
        ok[rows[hit]] = False
    return ok


def _selected(
    keep: np.ndarray,
    p: np.ndarray,
    n: np.ndarray,
    r: np.ndarray,
    key: np.ndarray,
    config: PredictorConfig,
    owner: np.ndarray | None = None,
) -> np.ndarray:
    """Of the rows ``keep`` that passed the depth and collision filters (ascending, in key
    order when ``owner`` is None), those NMS keeps (the best ``key`` of each group of
    duplicates), in ``key`` order, at most max_grasps. With ``owner`` (each row's input point,
    rows grouped by point with its bins most probable first) a point keeps only its first
    row (:func:`first_per_point`).
    """
    if owner is not None and len(keep):
        keep = first_per_point(keep, owner, key)
    if config.nms and len(keep):
        kept = non_maximum_suppression(
            p[keep], n[keep], r[keep], key[keep], config.nms_distance_m, config.nms_angle_deg
        )
        keep = keep[np.sort(kept)]  # back in key order
    if config.max_grasps is not None:
        keep = keep[: config.max_grasps]
    return keep


def first_per_point(keep: np.ndarray, owner: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Of the surviving rows ``keep`` (ascending; each point's bins most probable first), the
    first of each point, in decreasing ``key`` order (stable).

    Args:
        keep: (M,) ascending row indices.
        owner: (K,) the input point of every row.
        key: (K,) the ranking key of every row.
    """
    _, first = np.unique(owner[keep], return_index=True)
    keep = keep[np.sort(first)]
    return keep[np.argsort(-key[keep], kind="stable")]


@dataclass(frozen=True, eq=False)
class CandidatePlan:
    """The grasps of one pass over the candidates against one geometry cloud.

    Attributes:
        grasps: the grasps (maybe empty, maybe below the threshold).
        note: why they are empty or below the threshold ("" otherwise).
        tried: candidate rows that went through eq. 4 (points x the bins built for them).
        selection_ms: time in the depth and collision filters, NMS and the width.
        rotation_ms: time refining r.
    """

    grasps: GraspSet
    note: str
    tried: int
    selection_ms: float
    rotation_ms: float

    def after(self, first: CandidatePlan) -> CandidatePlan:
        """This plan as the fall-back of ``first``, which found nothing: counts and times
        summed, the note saying both.
        """
        found = f"{len(self.grasps)} grasps" if len(self.grasps) else "none either"
        note = (
            f"{first.note}; planned again without the continued crop edges "
            f"(crop_edges.fallback_uncropped): {self.note or found}"
        )
        return CandidatePlan(
            self.grasps,
            note,
            first.tried + self.tried,
            first.selection_ms + self.selection_ms,
            first.rotation_ms + self.rotation_ms,
        )
