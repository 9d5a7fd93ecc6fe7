"""Grasp candidate samplers of the sampling baselines: GPG on the cloud, antipodal on a depth map.

Both take the observed cloud in the scene frame (metres, z up, ground z = 0) and an explicit
``np.random.Generator``, are vectorised over candidates, and return :class:`Candidates` in the
package's grasp convention (``geometry/grasp.py``: p, outward normal n, opening r, eq. 4 depth
d; the gripper travels along -n, its fingertips reach p - d n).

* :func:`sample_gpg` (PointNetGPD's sampler, after ten Pas and Platt's Grasp Pose Generator):
  a local frame per seed point from k-nearest-neighbour PCA (normal = least-variance axis of
  the points, oriented towards the viewpoint; curvature axis a = least-variance axis of the
  neighbours' normals, the direction along which the surface does not bend, e.g. a cylinder's
  axis). The hand's fingers lie along a and it closes across it: the approach is -n rotated
  about a by an angle in ``±tilt_range_rad`` (GPG's rotations), the opening is then rotated
  about the approach by ``±opening_rotation_rad`` (rotations about the normal; a flat patch
  has no meaningful a) and the hand is shifted by up to ``±offset_m`` along the opening. The
  hand is pushed in along the approach until it touches the cloud (eq. 4,
  :func:`graspnet2.geometry.approach.approach_distance`); candidates blocked at the start,
  colliding with the cloud, reaching below the ground (or, optionally, past the cloud's xy
  bounds), or with fewer than ``min_closing_points`` points between the fingers are dropped.
* :func:`sample_antipodal` (GQ-CNN's sampler, after Dex-Net 2.0's antipodal depth-image
  sampler): edge pixels of the top-down depth map (:func:`render_topdown`) with their 2-D
  outward normals (the direction the height falls off), pairs of them within the gripper
  opening whose normals lie within the friction cone (atan mu, mu = 0.2) of the line joining
  them, and a top-down grasp at the pair's midpoint: n = +z, r along the pair, p at the
  highest point between the contacts, d a random offset in ``depth_offset_range_m`` capped by
  eq. 4 (so the fingers never go through the ground or a neighbour).

The vector :func:`topdown_grasps` turns (centre xy, angle, depth offset) into top-down
candidates; the GQ-CNN planner's cross-entropy method samples in that space.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import (
    TopDownConfig,
    TopDownImage,
    grasp_axis_angle,
    render_topdown,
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
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec

log = logging.getLogger(__name__)

#: (K,) angle of the xy projection of opening vectors, radians.
grasp_axis_angle_xy = grasp_axis_angle

#: Eq. 4 for the samplers: the hand backs off 5 mm after its first touch of the cloud and its
#: footprints are inflated by 2 mm (between-sample gaps), else it ends touching the object.
BASELINE_APPROACH = ApproachConfig(d_max_m=0.040, clearance_m=0.005, margin_m=0.002)

#: Where normals point when the camera pose is unknown: high above the tote centre (scene frame).
DEFAULT_VIEWPOINT_SCENE = (0.0, 0.0, 1.0)


def _positive(name: str, value: float, cls: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise BaselineError(f"{cls}.{name} must be > 0, got {value}")
    return value


def _non_negative(name: str, value: float, cls: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise BaselineError(f"{cls}.{name} must be >= 0, got {value}")
    return value


def _check_metres(name: str, value: float, cls: str) -> None:
    if value > 0.5:
        raise BaselineError(f"{cls}.{name}={value} m is implausibly large: lengths are metres")


# --------------------------------------------------------------------------------- candidates
@dataclass(frozen=True, eq=False)
class Candidates:
    """Sampled grasps (scene frame) before scoring.

    Attributes:
        grasps: (p, n, r, d) of K grasps, metres.
        width: (K,) finger separation that encloses the cloud between the fingers, metres.
    """

    grasps: GraspBatch
    width: np.ndarray

    def __post_init__(self) -> None:
        w = np.asarray(self.width, dtype=np.float64).reshape(-1)
        if w.shape != (len(self.grasps),):
            raise BaselineError(f"width must have shape ({len(self.grasps)},), got {w.shape}")
        object.__setattr__(self, "width", w)

    @classmethod
    def empty(cls) -> Candidates:
        z = np.zeros((0, 3))
        return cls(GraspBatch(z, z.copy(), z.copy(), np.zeros(0)), np.zeros(0))

    def __len__(self) -> int:
        return len(self.grasps)

    def __getitem__(self, index: slice | np.ndarray) -> Candidates:
        idx = np.atleast_1d(np.arange(len(self))[index])
        return Candidates(self.grasps[idx], self.width[idx])

    def poses(self) -> np.ndarray:
        """(K, 4, 4) ``T_scene_grasp`` (origin at the fingertips)."""
        return self.grasps.poses()

    def to_grasp_set(self, prob: np.ndarray, frame: str = "scene") -> GraspSet:
        """A :class:`GraspSet` sorted best first with score = category_prob = ``prob`` (K,)."""
        prob = np.asarray(prob, dtype=np.float64).reshape(-1)
        if len(self) == 0:
            return GraspSet.empty(frame)
        g = self.grasps
        return GraspSet.create(
            g.points, g.approach, g.opening, g.depth, self.width, prob, prob, frame=frame
        )

    @staticmethod
    def concatenate(parts: list[Candidates]) -> Candidates:
        parts = [c for c in parts if len(c)]
        if not parts:
            return Candidates.empty()
        cat = [np.concatenate([getattr(c.grasps, f) for c in parts]) for f in GRASP_ARRAYS]
        return Candidates(GraspBatch(*cat), np.concatenate([c.width for c in parts]))


GRASP_ARRAYS = ("points", "approach", "opening", "depth")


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


def estimate_normals(
    points: np.ndarray,
    query: np.ndarray,
    k: int,
    viewpoint: np.ndarray,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Outward normals by k-nearest-neighbour PCA, oriented towards ``viewpoint``.

    Args:
        points: (M, 3) the cloud, metres.
        query: (Q,) rows of ``points`` to estimate normals at.
        k: neighbours per point (including itself).
        viewpoint: (3,) e.g. the camera centre; a normal points to its side of the surface.
        tree: a k-d tree of ``points`` (built when None).

    Returns:
        (Q, 3) unit normals.
    """
    tree = tree if tree is not None else cKDTree(points)
    k = int(min(max(k, 3), len(points)))
    _, nb = tree.query(points[query], k=k)
    nb = nb.reshape(len(query), k)
    local = points[nb] - points[nb].mean(axis=1, keepdims=True)
    n = _smallest_eigvec(np.einsum("qki,qkj->qij", local, local))
    flip = np.sum(n * (np.asarray(viewpoint, np.float64) - points[query]), axis=1) < 0
    n[flip] *= -1.0
    return n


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


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate (K, 3) vectors about unit (K, 3) axes by (K,) angles, radians."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c)


def closing_region(gripper: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the box between the open fingers, grasp frame, metres: |x| <= w/2,
    |y| <= finger width / 2, z in [-finger_length, 0] (origin at the fingertips)."""
    half = np.array([0.5 * gripper.max_opening_m, 0.5 * gripper.finger_width_m, 0.0])
    return np.array([-half[0], -half[1], -gripper.finger_length_m]), np.array(
        [half[0], half[1], 0.0]
    )


def gripper_corners(
    T_scene_grasp: np.ndarray, gripper: GripperSpec, fingers_only: bool = False
) -> np.ndarray:
    """(K, C, 3) corners of the open gripper's boxes (C = 24; 16 for the fingers only) at each
    pose, scene frame."""
    T = np.asarray(T_scene_grasp, dtype=np.float64).reshape(-1, 4, 4)
    boxes = gripper.boxes()[:2] if fingers_only else gripper.boxes()
    corners = np.concatenate(
        [
            np.stack(np.meshgrid(*b.bounds_grasp().T, indexing="ij"), -1).reshape(-1, 3)
            for b in boxes
        ]
    )  # (C, 3) grasp frame
    return np.einsum("kij,cj->kci", T[:, :3, :3], corners) + T[:, None, :3, 3]


def gripper_in_view(
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
    points_scene: np.ndarray,
    ground_m: float,
    workspace_tolerance_m: float | None = None,
) -> np.ndarray:
    """(K,) the open gripper stays above the ground plane (every corner z > ``ground_m``) and,
    unless ``workspace_tolerance_m`` is None, its fingers over the observed workspace (their
    corners' xy at most that far outside the cloud's xy bounds: clouds are cropped to the
    tote, so an object may continue unseen beyond them; off by default because it also drops
    good grasps on objects at the tote's edge)."""
    c = gripper_corners(T_scene_grasp, gripper)
    ok = c[..., 2].min(axis=1) > ground_m
    if workspace_tolerance_m is not None:
        f = gripper_corners(T_scene_grasp, gripper, fingers_only=True)[..., :2]
        lo = points_scene[:, :2].min(axis=0) - workspace_tolerance_m
        hi = points_scene[:, :2].max(axis=0) + workspace_tolerance_m
        ok &= np.all((f >= lo) & (f <= hi), axis=(1, 2))
    return ok


# -------------------------------------------------------------------------------------- GPG
@dataclass(frozen=True)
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

    num_samples: int = 256
    min_height_m: float = 0.005
    normal_knn: int = 20
    curvature_knn: int = 20
    tilt_range_rad: float = math.radians(60.0)
    opening_rotation_rad: float = math.radians(30.0)
    offset_m: float = 0.01
    min_depth_m: float = 0.005
    min_closing_points: int = 5
    oversample: float = 3.0
    max_rounds: int = 4
    max_normal_points: int = 20000
    ground_clearance_m: float = 0.002
    workspace_tolerance_m: float | None = None
    approach: ApproachConfig = field(default_factory=lambda: BASELINE_APPROACH)

    def __post_init__(self) -> None:
        cls = "GPGConfig"
        for name in ("num_samples", "normal_knn", "curvature_knn", "max_rounds"):
            if int(getattr(self, name)) < 1:
                raise BaselineError(f"{cls}.{name} must be >= 1, got {getattr(self, name)}")
            object.__setattr__(self, name, int(getattr(self, name)))
        if int(self.min_closing_points) < 0 or int(self.max_normal_points) < 3:
            raise BaselineError(f"{cls}: min_closing_points >= 0 and max_normal_points >= 3")
        for name in (
            "min_height_m",
            "offset_m",
            "tilt_range_rad",
            "opening_rotation_rad",
            "ground_clearance_m",
        ):
            object.__setattr__(self, name, _non_negative(name, getattr(self, name), cls))
        for name in ("min_height_m", "offset_m"):
            _check_metres(name, getattr(self, name), cls)
        if self.tilt_range_rad > math.pi / 2 or self.opening_rotation_rad > math.pi / 2:
            raise BaselineError(f"{cls}: tilt_range_rad and opening_rotation_rad are <= pi/2")
        if not math.isfinite(float(self.min_depth_m)):
            raise BaselineError(f"{cls}.min_depth_m must be finite")
        if float(self.oversample) < 1.0:
            raise BaselineError(f"{cls}.oversample must be >= 1, got {self.oversample}")
        if isinstance(self.approach, dict):
            object.__setattr__(self, "approach", ApproachConfig(**self.approach))
        if not isinstance(self.approach, ApproachConfig):
            raise BaselineError(f"{cls}.approach must be an ApproachConfig")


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
    roi = np.flatnonzero(pts[:, 2] > config.min_height_m)
    if len(roi) < 3:
        return Candidates.empty()
    if len(roi) > config.max_normal_points:
        roi = np.sort(rng.choice(roi, config.max_normal_points, replace=False))
    index = index if index is not None else CloudIndex(pts)
    tree = index.tree if index.tree is not None else cKDTree(pts)
    normals = estimate_normals(pts, roi, config.normal_knn, _viewpoint(T_scene_cam), tree)
    roi_pts = pts[roi]
    roi_tree = cKDTree(roi_pts)
    lo, hi = closing_region(gripper)
    lo_inner = lo.copy()
    hi_inner = hi.copy()
    hi_inner[2] = -1e-3  # the surface under the fingertips is not "between the fingers"
    per_round = max(1, int(math.ceil(config.num_samples * config.oversample)))
    kept: list[Candidates] = []
    total = 0
    for _ in range(config.max_rounds):
        seeds = rng.integers(len(roi), size=per_round)
        frames = local_frames(roi_pts, normals, seeds, config.curvature_knn, roi_tree)
        tilt = rng.uniform(-config.tilt_range_rad, config.tilt_range_rad, per_round)
        spin = rng.uniform(-config.opening_rotation_rad, config.opening_rotation_rad, per_round)
        offset = rng.uniform(-config.offset_m, config.offset_m, per_round)
        # fingers along the curvature axis a, closing along b; tilt the hand about a
        n = _rotate(frames.normal, frames.axis, tilt)
        r = _rotate(frames.binormal, frames.axis, tilt)
        r = _rotate(r, n, spin)
        p = roi_pts[seeds] + offset[:, None] * r
        d = approach_distance(index, p, n, r, gripper, config.approach)
        ok = np.flatnonzero(d >= config.min_depth_m)
        if len(ok):
            T = grasp_frames(p[ok], n[ok], r[ok], d[ok])
            free = gripper_in_view(
                T, gripper, pts, config.ground_clearance_m, config.workspace_tolerance_m
            )
            free &= ~collides(index, T, gripper, cell_m=config.approach.cell_m)
            if config.min_closing_points > 0:
                hits = index.points_in_box(T, lo_inner, hi_inner, cell_m=config.approach.cell_m)
                count = _unique_counts(hits.frame, hits.point, len(T), len(index))
                free &= count >= config.min_closing_points
            ok = ok[free]
        if len(ok):
            T = grasp_frames(p[ok], n[ok], r[ok], d[ok])
            width = opening_width(index, T, gripper, config.approach.cell_m)
            kept.append(Candidates(GraspBatch(p[ok], n[ok], r[ok], d[ok]), width))
            total += len(ok)
        if total >= config.num_samples:
            break
    out = Candidates.concatenate(kept)
    if len(out) < config.num_samples:
        log.debug("GPG found %d of %d candidates", len(out), config.num_samples)
    return out[: config.num_samples]


def _unique_counts(frame: np.ndarray, point: np.ndarray, K: int, M: int) -> np.ndarray:
    """Distinct points per frame of a :class:`BoxHits` (pairs may repeat)."""
    if not len(frame):
        return np.zeros(K, dtype=np.int64)
    key = np.unique(frame.astype(np.int64) * max(M, 1) + point.astype(np.int64))
    return np.bincount(key // max(M, 1), minlength=K)


# -------------------------------------------------------------------------------- antipodal
@dataclass(frozen=True)
class AntipodalConfig:
    """The antipodal top-down sampler (see the module docstring); metres and radians.

    Attributes:
        num_samples: grasps wanted per call.
        friction_coef: mu of the friction cone (half-angle atan mu; paper and Dex-Net: 0.2...
            0.5, here the labels' 0.2).
        min_width_m: smallest contact separation.
        width_margin_m: the contacts must be at most max opening - 2 x this apart.
        edge_slope: an edge pixel's height gradient |dz/dxy| exceeds this (1.0: 45 degrees).
        min_height_m: edge pixels must lie this far above the ground (the object side).
        smoothing_px: Gaussian sigma applied to the depth map before the gradient, pixels.
        max_edge_pixels: at most this many first contacts (a seeded subset); every edge pixel
            within the opening of one is tried as its second contact.
        depth_offset_range_m: the fingertips go U(range) below the highest point between the
            contacts, capped by eq. 4.
        line_samples: points sampled between the contacts to find that highest point.
        collision_check: drop grasps whose open gripper holds cloud points.
        ground_clearance_m: the fingertips stay this far above the ground plane z = 0.
        workspace_tolerance_m: as :class:`GPGConfig`'s.
        topdown: the depth map rendered from the cloud.
        approach: eq. 4's settings (as GPG's).
    """

    num_samples: int = 256
    friction_coef: float = 0.2
    min_width_m: float = 0.004
    width_margin_m: float = 0.002
    edge_slope: float = 1.0
    min_height_m: float = 0.005
    smoothing_px: float = 0.7
    max_edge_pixels: int = 2000
    depth_offset_range_m: tuple[float, float] = (0.01, 0.04)
    line_samples: int = 12
    collision_check: bool = True
    ground_clearance_m: float = 0.002
    workspace_tolerance_m: float | None = None
    topdown: TopDownConfig = field(default_factory=TopDownConfig)
    approach: ApproachConfig = field(default_factory=lambda: BASELINE_APPROACH)

    def __post_init__(self) -> None:
        cls = "AntipodalConfig"
        for name in ("num_samples", "max_edge_pixels", "line_samples"):
            if int(getattr(self, name)) < 1:
                raise BaselineError(f"{cls}.{name} must be >= 1, got {getattr(self, name)}")
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("friction_coef", "edge_slope"):
            object.__setattr__(self, name, _positive(name, getattr(self, name), cls))
        for name in (
            "min_width_m",
            "width_margin_m",
            "min_height_m",
            "smoothing_px",
            "ground_clearance_m",
        ):
            object.__setattr__(self, name, _non_negative(name, getattr(self, name), cls))
        lo, hi = (float(v) for v in self.depth_offset_range_m)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise BaselineError(f"{cls}.depth_offset_range_m must be 0 <= lo <= hi metres")
        _check_metres("depth_offset_range_m", hi, cls)
        object.__setattr__(self, "depth_offset_range_m", (lo, hi))
        if isinstance(self.topdown, dict):
            object.__setattr__(self, "topdown", TopDownConfig(**self.topdown))
        if isinstance(self.approach, dict):
            object.__setattr__(self, "approach", ApproachConfig(**self.approach))
        if not isinstance(self.topdown, TopDownConfig):
            raise BaselineError(f"{cls}.topdown must be a TopDownConfig")
        if not isinstance(self.approach, ApproachConfig):
            raise BaselineError(f"{cls}.approach must be an ApproachConfig")

    @property
    def cone_cos(self) -> float:
        """cos of the friction cone's half-angle, atan(mu)."""
        return math.cos(math.atan(self.friction_coef))


@dataclass(frozen=True, eq=False)
class AntipodalPairs:
    """Contact pairs found on a depth map (scene xy, metres).

    Attributes:
        c1: (P, 2) first contact; c2: (P, 2) second contact.
        n1: (P, 2) unit 2-D outward normal at c1; n2 likewise at c2.
    """

    c1: np.ndarray
    c2: np.ndarray
    n1: np.ndarray
    n2: np.ndarray

    def __len__(self) -> int:
        return int(self.c1.shape[0])


def edge_pixels(image: TopDownImage, config: AntipodalConfig) -> tuple[np.ndarray, np.ndarray]:
    """Object-side edge pixels of the depth map and their 2-D outward normals.

    Returns:
        xy (E, 2) scene-frame pixel centres, metres; normals (E, 2) unit, pointing where the
        height falls off.
    """
    from scipy.ndimage import gaussian_filter

    height = image.height_m
    if config.smoothing_px > 0:
        height = gaussian_filter(height, config.smoothing_px, mode="nearest")
    gy, gx = np.gradient(height, image.pixel_m)  # rows are y, columns x
    slope = np.hypot(gx, gy)
    edge = (slope > config.edge_slope) & (image.height_m > config.min_height_m)
    rows, cols = np.nonzero(edge)
    normals = -np.stack([gx[rows, cols], gy[rows, cols]], axis=1) / slope[rows, cols, None]
    return image.pixel_xy(rows, cols), normals


def antipodal_pairs(
    image: TopDownImage, gripper: GripperSpec, config: AntipodalConfig, rng: np.random.Generator
) -> AntipodalPairs:
    """Edge-pixel pairs within the opening whose normals lie in each other's friction cone."""
    xy, nrm = edge_pixels(image, config)
    empty = AntipodalPairs(*(np.zeros((0, 2)) for _ in range(4)))
    if len(xy) < 2:
        return empty
    first = np.arange(len(xy))
    if len(first) > config.max_edge_pixels:
        first = np.sort(rng.choice(first, config.max_edge_pixels, replace=False))
    max_w = gripper.max_opening_m - 2.0 * config.width_margin_m
    # every edge pixel within the opening is a partner (nearest neighbours would all lie on the
    # same edge as the first contact)
    lists = cKDTree(xy).query_ball_point(xy[first], max_w, return_sorted=False)
    lengths = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    if lengths.sum() == 0:
        return empty
    i = np.repeat(first, lengths)
    j = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    # each unordered pair once when every pixel was a first contact
    keep = (j > i) if len(first) == len(xy) else (j != i)
    dist = np.linalg.norm(xy[j] - xy[i], axis=1)
    keep &= dist >= max(config.min_width_m, 1e-9)
    i, j = i[keep], j[keep]
    v = (xy[j] - xy[i]) / np.linalg.norm(xy[j] - xy[i], axis=1, keepdims=True)
    cos = config.cone_cos
    anti = (np.sum(nrm[i] * -v, axis=1) >= cos) & (np.sum(nrm[j] * v, axis=1) >= cos)
    i, j = i[anti], j[anti]
    return AntipodalPairs(xy[i], xy[j], nrm[i], nrm[j])


def topdown_grasps(
    center_xy: np.ndarray,
    angle_rad: np.ndarray,
    depth_offset_m: np.ndarray,
    image: TopDownImage,
    index: CloudIndex,
    gripper: GripperSpec,
    config: AntipodalConfig,
) -> tuple[Candidates, np.ndarray]:
    """Top-down grasps (n = +z) from centre, opening angle and fingertip depth offset.

    p is the highest point of the depth map on the opening axis between the open fingers
    (``line_samples`` bilinear samples), d = min(offset, eq. 4, height of p above the ground
    less ``ground_clearance_m``), so the fingers stop above the ground and neighbours. A grasp
    whose gripper leaves the cloud's xy bounds is invalid (:func:`gripper_in_view`).

    Args:
        center_xy: (K, 2) grasp centres, scene frame, metres.
        angle_rad: (K,) opening direction (cos, sin, 0), radians.
        depth_offset_m: (K,) wanted fingertip depth below p, metres.
        image: the depth map.
        index: the cloud.
        gripper: the gripper.
        config: sampler settings (approach, collision check).

    Returns:
        (candidates, valid): all K grasps, and (K,) whether each is usable (inside the map,
        d >= 0 and, with ``collision_check``, collision-free). Invalid grasps keep d clipped
        to >= 0.
    """
    c = np.asarray(center_xy, dtype=np.float64).reshape(-1, 2)
    phi = np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    K = len(c)
    r = np.stack([np.cos(phi), np.sin(phi), np.zeros(K)], axis=1)
    half = 0.5 * (gripper.max_opening_m - 2.0 * config.width_margin_m)
    t = np.linspace(-half, half, config.line_samples)
    line = c[:, None, :] + t[None, :, None] * r[:, None, :2]
    z_top = image.height_at(line.reshape(-1, 2)).reshape(K, -1).max(axis=1)
    p = np.concatenate([c, z_top[:, None]], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (K, 1))
    d_eq4 = approach_distance(index, p, n, r, gripper, config.approach)
    d = np.minimum(np.asarray(depth_offset_m, dtype=np.float64).reshape(-1), d_eq4)
    d = np.minimum(d, z_top - config.ground_clearance_m)
    valid = image.contains(c) & (d >= 0.0)
    d = np.maximum(d, 0.0)
    T = grasp_frames(p, n, r, d)
    valid &= gripper_in_view(T, gripper, index.points, 0.0, config.workspace_tolerance_m)
    if config.collision_check and np.any(valid):
        rows = np.flatnonzero(valid)
        valid[rows] &= ~collides(index, T[rows], gripper, cell_m=config.approach.cell_m)
    width = np.full(K, gripper.max_opening_m)
    if np.any(valid):
        rows = np.flatnonzero(valid)
        width[rows] = opening_width(index, T[rows], gripper, config.approach.cell_m)
    return Candidates(GraspBatch(p, n, r, d), width), valid


def sample_antipodal(
    points_scene: np.ndarray,
    gripper: GripperSpec,
    config: AntipodalConfig,
    rng: np.random.Generator,
    image: TopDownImage | None = None,
    index: CloudIndex | None = None,
) -> tuple[Candidates, np.ndarray]:
    """Antipodal top-down candidates on a cloud (module docstring).

    Args:
        points_scene: (M, 3) observed cloud, scene frame, metres.
        gripper: the gripper.
        config: the sampler settings.
        rng: the generator.
        image: the depth map of the cloud to reuse (rendered with ``config.topdown`` if None).
        index: a :class:`CloudIndex` of the cloud to reuse.

    Returns:
        (candidates, params): at most ``num_samples`` usable grasps and their (K, 4) sampling
        parameters [centre x, centre y, angle, depth offset] (the CEM's search space).
    """
    pts = np.asarray(points_scene, dtype=np.float64)
    image = image if image is not None else render_topdown(pts, config.topdown)
    index = index if index is not None else CloudIndex(pts)
    pairs = antipodal_pairs(image, gripper, config, rng)
    if len(pairs) == 0:
        return Candidates.empty(), np.zeros((0, 4))
    out_c: list[Candidates] = []
    out_p: list[np.ndarray] = []
    total = 0
    for _ in range(3):  # a few rounds: some pairs give blocked or colliding grasps
        pick = rng.choice(len(pairs), config.num_samples, replace=len(pairs) < config.num_samples)
        centre = 0.5 * (pairs.c1[pick] + pairs.c2[pick])
        axis = pairs.c2[pick] - pairs.c1[pick]
        angle = np.mod(np.arctan2(axis[:, 1], axis[:, 0]), np.pi)
        offset = rng.uniform(*config.depth_offset_range_m, size=len(pick))
        cand, valid = topdown_grasps(centre, angle, offset, image, index, gripper, config)
        out_c.append(cand[valid])
        out_p.append(np.stack([centre[:, 0], centre[:, 1], angle, offset], axis=1)[valid])
        total += int(valid.sum())
        if total >= config.num_samples:
            break
    cands = Candidates.concatenate(out_c)[: config.num_samples]
    return cands, np.concatenate(out_p)[: config.num_samples]
