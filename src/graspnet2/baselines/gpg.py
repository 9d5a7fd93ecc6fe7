"""PointNetGPD's candidate sampler, GPG: frames from normals and curvature axes, turned, pushed."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.sampling import (
    BASELINE_APPROACH,
    DEFAULT_VIEWPOINT_SCENE,
    Candidates,
    _rotate,
    closing_region,
    gripper_in_view,
)
from graspnet2.geometry.approach import (
    ApproachConfig,
    CloudIndex,
    approach_distance,
    collides,
    grasp_frames,
    opening_width,
)
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.geometry.normals import oriented_normals
from graspnet2.validation import checked, frozen_config, spec

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------ local frames
@dataclass(frozen=True, eq=False)
class LocalFrames:
    """Per query point: unit outward normal n, curvature axis a (orthogonal to n), b = n x a.

    All (Q, 3) float64, scene frame.
    """

    normal: np.ndarray
    axis: np.ndarray
    binormal: np.ndarray


def _smallest_eigvec(cov: np.ndarray) -> np.ndarray:
    """(Q, 3) eigenvector of the smallest eigenvalue of each symmetric (Q, 3, 3) matrix."""
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def local_frames(
    points: np.ndarray,
    normals: np.ndarray,
    seeds: np.ndarray,
    k: int,
    tree: cKDTree | None = None,
) -> LocalFrames:
    """GPG's frame at each seed: the seed's normal and the curvature axis of its neighbourhood.

    Args:
        points: (M, 3) points with estimated ``normals`` (M, 3).
        normals: (M, 3) unit normals of ``points``.
        seeds: (S,) rows of ``points``.
        k: neighbours whose normals define the curvature axis.
        tree: a k-d tree of ``points``.

    Returns:
        The frames (S rows). Where the normals do not vary (a plane) the axis is an arbitrary
        tangent direction.
    """
    tree = tree if tree is not None else cKDTree(points)
    k = int(min(max(k, 3), len(points)))
    _, nb = tree.query(points[seeds], k=k)
    nb = nb.reshape(len(seeds), k)
    nn_ = normals[nb]
    a = _smallest_eigvec(np.einsum("qki,qkj->qij", nn_, nn_))
    n = normals[seeds]
    a = a - np.sum(a * n, axis=1, keepdims=True) * n
    bad = np.linalg.norm(a, axis=1) < 1e-6
    if np.any(bad):
        helper = np.where(np.abs(n[bad, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        a[bad] = np.cross(n[bad], helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return LocalFrames(n, a, np.cross(n, a))


# -------------------------------------------------------------------------------------- GPG
@frozen_config(BaselineError, prefix="GPGConfig.", coerce=True)
class GPGConfig:
    """The GPG-style sampler (see the module docstring); metres and radians.

    Attributes:
        num_samples: collision-free candidates wanted per call (fewer when the cloud does not
            offer them).
        min_height_m: seed points must lie this far above the ground (z = 0): grasps on
            objects, not on the table (GPG removes the table plane).
        normal_knn: neighbours of the normal estimate (PCA of their positions).
        curvature_knn: neighbours whose normals give the curvature axis.
        tilt_range_rad: the approach is -n rotated about the curvature axis by U(±this).
        opening_rotation_rad: the opening is rotated about the approach by U(±this).
        offset_m: the hand is shifted along its opening axis by U(±this).
        min_depth_m: smallest eq. 4 depth d kept (d < 0: blocked at the start).
        min_closing_points: fewest cloud points between the fingers (GPG: the hand must
            contain part of the object).
        oversample: candidates drawn per round, as a multiple of ``num_samples``.
        max_rounds: rounds of drawing before giving up on reaching ``num_samples``.
        max_normal_points: at most this many above-ground points get normals (a seeded
            subset; bounds the cost on dense clouds).
        ground_clearance_m: every corner of the open gripper stays this far above the ground
            plane z = 0 (known in the scene frame; the cloud may not show the ground in
            occlusion shadows).
        workspace_tolerance_m: None, or drop grasps whose fingers reach farther than this
            outside the cloud's xy bounds (:func:`gripper_in_view`).
        approach: eq. 4's settings: d_max = 40 mm (the hand goes at most that far past p) and
            a clearance, the GPG hand's back-off after its first touch (eq. 4 on a sparse
            partial cloud overshoots the true contact by millimetres).
    """

    num_samples: int = checked(256, ge=1)
    min_height_m: float = checked(0.005, ge=0, implausible_above=0.5)
    normal_knn: int = checked(20, ge=1)
    curvature_knn: int = checked(20, ge=1)
    tilt_range_rad: float = checked(math.radians(60.0), ge=0, le=math.pi / 2, note="at most pi / 2")
    opening_rotation_rad: float = checked(
        math.radians(30.0), ge=0, le=math.pi / 2, note="at most pi / 2"
    )
    offset_m: float = checked(0.01, ge=0, implausible_above=0.5)
    min_depth_m: float = checked(0.005)
    min_closing_points: int = checked(5, ge=0)
    oversample: float = checked(3.0, ge=1, finite=False)
    max_rounds: int = checked(4, ge=1)
    max_normal_points: int = checked(20000, ge=3)
    ground_clearance_m: float = checked(0.002, ge=0)
    workspace_tolerance_m: float | None = None
    approach: ApproachConfig = field(default_factory=lambda: BASELINE_APPROACH, metadata=spec())


def _viewpoint(T_scene_cam: np.ndarray | None) -> np.ndarray:
    if T_scene_cam is None:
        return np.asarray(DEFAULT_VIEWPOINT_SCENE, dtype=np.float64)
    return np.asarray(T_scene_cam, dtype=np.float64)[:3, 3]


def sample_gpg(
    points_scene: np.ndarray,
    gripper: GripperSpec,
    config: GPGConfig,
    rng: np.random.Generator,
    T_scene_cam: np.ndarray | None = None,
    index: CloudIndex | None = None,
) -> Candidates:
    """GPG candidates on a cloud (module docstring).

    Args:
        points_scene: (M, 3) observed cloud, scene frame, metres.
        gripper: the gripper.
        config: the sampler settings.
        rng: the generator; the same seed and cloud give the same candidates.
        T_scene_cam: the camera pose (normals face its centre); None: a point 1 m above the
            origin.
        index: a :class:`CloudIndex` of ``points_scene`` to reuse.

    Returns:
        At most ``config.num_samples`` collision-free candidates, in sampling order.
    """
    pts = np.asarray(points_scene, dtype=np.float64)
    cloud = _GPGCloud.build(pts, gripper, config, rng, T_scene_cam, index)
    if cloud is None:
        return Candidates.empty()
    per_round = max(1, int(math.ceil(config.num_samples * config.oversample)))
    kept: list[Candidates] = []
    total = 0
    for _ in range(config.max_rounds):
        p, n, r = _draw_hands(cloud, config, rng, per_round)
        found = _feasible_hands(cloud, gripper, config, p, n, r)
        if found is not None:
            kept.append(found)
            total += len(found)
        if total >= config.num_samples:
            break
    out = Candidates.concatenate(kept)
    if len(out) < config.num_samples:
        log.debug("GPG found %d of %d candidates", len(out), config.num_samples)
    return out[: config.num_samples]


@dataclass(frozen=True, eq=False)
class _GPGCloud:
    """The cloud as GPG samples it: the above-ground points with normals, and the indexes.

    Attributes:
        pts: (M, 3) the whole cloud, scene frame, metres.
        index: a :class:`CloudIndex` of ``pts``.
        roi_pts: (R, 3) the above-ground points that get normals.
        normals: (R, 3) their outward unit normals.
        roi_tree: a k-d tree of ``roi_pts``.
        lo_inner, hi_inner: (3,) the closing region between the fingers, grasp frame.
    """

    pts: np.ndarray
    index: CloudIndex
    roi_pts: np.ndarray
    normals: np.ndarray
    roi_tree: cKDTree
    lo_inner: np.ndarray
    hi_inner: np.ndarray

    @classmethod
    def build(
        cls,
        pts: np.ndarray,
        gripper: GripperSpec,
        config: GPGConfig,
        rng: np.random.Generator,
        T_scene_cam: np.ndarray | None,
        index: CloudIndex | None,
    ) -> _GPGCloud | None:
        """Normals of (a seeded subset of) the above-ground points; None below 3 of them."""
        roi = np.flatnonzero(pts[:, 2] > config.min_height_m)
        if len(roi) < 3:
            return None
        if len(roi) > config.max_normal_points:
            roi = np.sort(rng.choice(roi, config.max_normal_points, replace=False))
        index = index if index is not None else CloudIndex(pts)
        tree = index.tree if index.tree is not None else cKDTree(pts)
        normals = oriented_normals(pts, roi, config.normal_knn, _viewpoint(T_scene_cam), tree)
        roi_pts = pts[roi]
        roi_tree = cKDTree(roi_pts)
        lo, hi = closing_region(gripper)
        lo_inner = lo.copy()
        hi_inner = hi.copy()
        hi_inner[2] = -1e-3  # the surface under the fingertips is not "between the fingers"
        return cls(pts, index, roi_pts, normals, roi_tree, lo_inner, hi_inner)


def _draw_hands(
    cloud: _GPGCloud, config: GPGConfig, rng: np.random.Generator, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, n, r) (count, 3) of hands at random seeds: frames tilted, turned and shifted."""
    seeds = rng.integers(len(cloud.roi_pts), size=count)
    frames = local_frames(cloud.roi_pts, cloud.normals, seeds, config.curvature_knn, cloud.roi_tree)
    tilt = rng.uniform(-config.tilt_range_rad, config.tilt_range_rad, count)
    spin = rng.uniform(-config.opening_rotation_rad, config.opening_rotation_rad, count)
    offset = rng.uniform(-config.offset_m, config.offset_m, count)
    # fingers along the curvature axis a, closing along b; tilt the hand about a
    n = _rotate(frames.normal, frames.axis, tilt)
    r = _rotate(frames.binormal, frames.axis, tilt)
    r = _rotate(r, n, spin)
    p = cloud.roi_pts[seeds] + offset[:, None] * r
    return p, n, r


def _feasible_hands(
    cloud: _GPGCloud,
    gripper: GripperSpec,
    config: GPGConfig,
    p: np.ndarray,
    n: np.ndarray,
    r: np.ndarray,
) -> Candidates | None:
    """The hands deep enough, in view, collision-free and holding points; None if none is."""
    index = cloud.index
    d = approach_distance(index, p, n, r, gripper, config.approach)
    ok = np.flatnonzero(d >= config.min_depth_m)
    if len(ok):
        T = grasp_frames(p[ok], n[ok], r[ok], d[ok])
        free = gripper_in_view(
            T, gripper, cloud.pts, config.ground_clearance_m, config.workspace_tolerance_m
        )
        free &= ~collides(index, T, gripper, cell_m=config.approach.cell_m)
        if config.min_closing_points > 0:
            hits = index.points_in_box(
                T, cloud.lo_inner, cloud.hi_inner, cell_m=config.approach.cell_m
            )
            count = _unique_counts(hits.frame, hits.point, len(T), len(index))
            free &= count >= config.min_closing_points
        ok = ok[free]
    if not len(ok):
        return None
    T = grasp_frames(p[ok], n[ok], r[ok], d[ok])
    width = opening_width(index, T, gripper, config.approach.cell_m)
    return Candidates(GraspBatch(p[ok], n[ok], r[ok], d[ok]), width)


def _unique_counts(frame: np.ndarray, point: np.ndarray, K: int, M: int) -> np.ndarray:
    """Distinct points per frame of a :class:`BoxHits` (pairs may repeat)."""
    if not len(frame):
        return np.zeros(K, dtype=np.int64)
    key = np.unique(frame.astype(np.int64) * max(M, 1) + point.astype(np.int64))
    return np.bincount(key // max(M, 1), minlength=K)
