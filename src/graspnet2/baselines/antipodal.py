"""GQ-CNN's candidate sampler: antipodal pairs of depth-image edge pixels, grasped top-down."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import (
    TopDownConfig,
    TopDownImage,
    render_topdown,
)
from graspnet2.baselines.sampling import (
    BASELINE_APPROACH,
    Candidates,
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
from graspnet2.validation import checked, frozen_config, spec


# -------------------------------------------------------------------------------- antipodal
@frozen_config(BaselineError, prefix="AntipodalConfig.", coerce=True)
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
        workspace_tolerance_m: as :class:`.gpg.GPGConfig`'s.
        topdown: the depth map rendered from the cloud.
        approach: eq. 4's settings (as GPG's).
    """

    num_samples: int = checked(256, ge=1)
    friction_coef: float = checked(0.2, gt=0)
    min_width_m: float = checked(0.004, ge=0)
    width_margin_m: float = checked(0.002, ge=0)
    edge_slope: float = checked(1.0, gt=0)
    min_height_m: float = checked(0.005, ge=0)
    smoothing_px: float = checked(0.7, ge=0)
    max_edge_pixels: int = checked(2000, ge=1)
    depth_offset_range_m: tuple[float, float] = checked(
        (0.01, 0.04), ge=0, le=0.5, ordered=True, note="metres"
    )
    line_samples: int = checked(12, ge=1)
    collision_check: bool = True
    ground_clearance_m: float = checked(0.002, ge=0)
    workspace_tolerance_m: float | None = None
    topdown: TopDownConfig = field(default_factory=TopDownConfig, metadata=spec())
    approach: ApproachConfig = field(default_factory=lambda: BASELINE_APPROACH, metadata=spec())

    @property
    def cone_cos(self) -> float:
        """The cosine of the friction cone's half-angle, atan(mu)."""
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
