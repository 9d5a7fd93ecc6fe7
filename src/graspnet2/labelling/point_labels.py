"""Per-point labels and masks of a camera view (paper Algorithm 1 steps 16-17, section IV.B).

The observed cloud y gets label 0 everywhere and mask [0, 0, 1, 0] on the ground (only the
category is trained there) and [0, 0, 0, 0] on objects. Every grasp point that the camera saw
(its nearest observed point within R = 1 mm, a kd-tree query) is added to the cloud:
p_pos with label [n, r, 1, score] and mask [1, 1, 1, 1]; p~_neg and p_neg with label
[n, 0, 0, 0] and mask [1, 0, 1, 1]. The score label takes the place of the paper's Q_c
(docs/quality.md). Optionally, observed object points that took a planned positive's grasp by
label transfer (:mod:`graspnet2.labelling.label_transfer`) get [n', r', 1, score] and mask
[1, 1, 1, 1]; their ``source`` stays "observed object point" (they are camera points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.labelling.label_transfer import TransferredLabels
from graspnet2.labelling.scene_grasps import SceneGrasps

# point_source values (kept in sync with graspnet2.data.schema)
SOURCE_GROUND, SOURCE_OBJECT, SOURCE_POS, SOURCE_SCENE_NEG, SOURCE_NEG = 0, 1, 2, 3, 4
GROUND_SEGMENT = -1


@dataclass(frozen=True)
class LabelledCloud:
    """The training cloud y_t of one view with its labels and masks.

    Attributes:
        points_world: (N, 3) float32, metres.
        labels: (N, 8) float32 [n, r, Q_b, score].
        masks: (N, 4) float32 [m_normal, m_rotation, m_category, m_score].
        source: (N,) int8 point source (SOURCE_* constants).
        segment: (N,) int16, -1 ground, k object index.
        pos_index: (P_visible,) index into SceneGrasps' positives of each added p_pos.
        rotation_mask: (N,) uint64 each point's rotation set relative to its label r
            (``data/schema.py``): the scene positives' (``SceneGrasps.pos_rotation_mask``)
            and the transferred ones' (``TransferredLabels.rotation_mask``); 0 where r is not
            supervised.
    """

    points_world: np.ndarray
    labels: np.ndarray
    masks: np.ndarray
    source: np.ndarray
    segment: np.ndarray
    pos_index: np.ndarray
    rotation_mask: np.ndarray | None = None


def _visible(tree: cKDTree | None, points: np.ndarray, radius_m: float) -> np.ndarray:
    if tree is None or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    dist, _ = tree.query(points, k=1, distance_upper_bound=radius_m)
    return np.isfinite(dist)


@dataclass(frozen=True)
class _CloudPart:
    """Rows of the labelled cloud from one source, before the dtype casts."""

    points: np.ndarray  # (K, 3) metres
    labels: np.ndarray  # (K, 8)
    masks: np.ndarray  # (K, 4)
    rotation_mask: np.ndarray  # (K,) uint64
    source: np.ndarray  # (K,)
    segment: np.ndarray  # (K,)


def _observed_part(
    points_world: np.ndarray, segment: np.ndarray, transferred: TransferredLabels | None
) -> _CloudPart:
    """The observed points: category-only on the ground, transferred positives on objects."""
    N = len(points_world)
    ground = segment == GROUND_SEGMENT
    labels = np.zeros((N, 8))
    masks = np.zeros((N, 4))
    rotations = np.zeros(N, dtype=np.uint64)
    masks[ground, 2] = 1.0
    if transferred is not None and len(transferred.index):
        rows = transferred.index
        if np.any(ground[rows]):
            raise ValueError("label transfer must not label ground points")
        labels[rows, 0:3] = transferred.approach
        labels[rows, 3:6] = transferred.opening
        labels[rows, 6] = 1.0
        labels[rows, 7] = transferred.score
        masks[rows] = 1.0
        rotations[rows] = (
            transferred.rotation_mask if transferred.rotation_mask is not None else np.uint64(1)
        )
    sources = np.where(ground, SOURCE_GROUND, SOURCE_OBJECT)
    return _CloudPart(points_world, labels, masks, rotations, sources, segment)


def _positive_part(
    tree: cKDTree | None, grasps: SceneGrasps, radius_m: float
) -> tuple[_CloudPart, np.ndarray]:
    """The visible positives p_pos (label [n, r, 1, score], every mask on) and their index."""
    pos = grasps.pos_grasps
    seen = np.flatnonzero(_visible(tree, pos.points, radius_m))
    lab = np.zeros((len(seen), 8))
    lab[:, 0:3] = pos.approach[seen]
    lab[:, 3:6] = pos.opening[seen]
    lab[:, 6] = 1.0
    lab[:, 7] = grasps.pos_score[seen]
    sets = np.asarray(grasps.pos_rotation_mask, dtype=np.uint64)
    part = _CloudPart(
        points=pos.points[seen],
        labels=lab,
        masks=np.ones((len(seen), 4)),
        rotation_mask=(
            sets[seen] if len(sets) == grasps.num_pos else np.ones(len(seen), np.uint64)
        ),
        source=np.full(len(seen), SOURCE_POS),
        segment=grasps.pos_object[seen],
    )
    return part, seen


def _negative_part(
    tree: cKDTree | None,
    points: np.ndarray,
    normals: np.ndarray,
    object_index: np.ndarray,
    source: int,
    radius_m: float,
) -> _CloudPart:
    """The visible negatives of one kind: label [n, 0, 0, 0], mask [1, 0, 1, 1]."""
    vis = np.flatnonzero(_visible(tree, points, radius_m))
    lab = np.zeros((len(vis), 8))
    lab[:, 0:3] = normals[vis]
    return _CloudPart(
        points=points[vis],
        labels=lab,
        masks=np.tile([1.0, 0.0, 1.0, 1.0], (len(vis), 1)),
        rotation_mask=np.zeros(len(vis), dtype=np.uint64),
        source=np.full(len(vis), source),
        segment=object_index[vis],
    )


def label_view(
    points_world: np.ndarray,
    segment: np.ndarray,
    grasps: SceneGrasps,
    radius_m: float = 0.001,
    transferred: TransferredLabels | None = None,
) -> LabelledCloud:
    """Build y_t, l_t, m_t for one observed cloud (Algorithm 1 step 17).

    Args:
        points_world: (N, 3) observed points (cropped to the tote), metres.
        segment: (N,) -1 for ground points, else the object index.
        grasps: the scene's grasp labels (steps 4-15), world frame.
        radius_m: R, the kd-tree query radius (paper: 1 mm).
        transferred: observed rows that become positives by label transfer (None: none).

    Returns:
        The labelled cloud: the observed points first, then the visible grasp points.
    """
    points_world = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    segment = np.asarray(segment).reshape(-1)
    tree = cKDTree(points_world) if len(points_world) else None
    observed = _observed_part(points_world, segment, transferred)
    positives, seen = _positive_part(tree, grasps, radius_m)
    parts = [
        observed,
        positives,
        _negative_part(
            tree,
            grasps.scene_neg_points,
            grasps.scene_neg_normals,
            grasps.scene_neg_object,
            SOURCE_SCENE_NEG,
            radius_m,
        ),
        _negative_part(
            tree, grasps.neg_points, grasps.neg_normals, grasps.neg_object, SOURCE_NEG, radius_m
        ),
    ]
    return LabelledCloud(
        points_world=np.concatenate([p.points for p in parts]).astype(np.float32),
        labels=np.concatenate([p.labels for p in parts]).astype(np.float32),
        masks=np.concatenate([p.masks for p in parts]).astype(np.float32),
        source=np.concatenate([p.source for p in parts]).astype(np.int8),
        segment=np.concatenate([p.segment for p in parts]).astype(np.int16),
        pos_index=seen.astype(np.int64),
        rotation_mask=np.concatenate([p.rotation_mask for p in parts]),
    )
