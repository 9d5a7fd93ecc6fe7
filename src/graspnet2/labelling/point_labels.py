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
    N = len(points_world)
    tree = cKDTree(points_world) if N else None

    ground = segment == GROUND_SEGMENT
    labels = [np.zeros((N, 8))]
    masks = [np.zeros((N, 4))]
    rotations = [np.zeros(N, dtype=np.uint64)]
    masks[0][ground, 2] = 1.0
    if transferred is not None and len(transferred.index):
        rows = transferred.index
        if np.any(ground[rows]):
            raise ValueError("label transfer must not label ground points")
        labels[0][rows, 0:3] = transferred.approach
        labels[0][rows, 3:6] = transferred.opening
        labels[0][rows, 6] = 1.0
        labels[0][rows, 7] = transferred.score
        masks[0][rows] = 1.0
        rotations[0][rows] = (
            transferred.rotation_mask if transferred.rotation_mask is not None else np.uint64(1)
        )
    sources = [np.where(ground, SOURCE_GROUND, SOURCE_OBJECT)]
    segments = [segment]
    points = [points_world]

    pos = grasps.pos_grasps
    seen = np.flatnonzero(_visible(tree, pos.points, radius_m))
    lab = np.zeros((len(seen), 8))
    lab[:, 0:3] = pos.approach[seen]
    lab[:, 3:6] = pos.opening[seen]
    lab[:, 6] = 1.0
    lab[:, 7] = grasps.pos_score[seen]
    points.append(pos.points[seen])
    labels.append(lab)
    masks.append(np.ones((len(seen), 4)))
    sets = np.asarray(grasps.pos_rotation_mask, dtype=np.uint64)
    rotations.append(sets[seen] if len(sets) == grasps.num_pos else np.ones(len(seen), np.uint64))
    sources.append(np.full(len(seen), SOURCE_POS))
    segments.append(grasps.pos_object[seen])

    for pts, nrm, obj, src in (
        (
            grasps.scene_neg_points,
            grasps.scene_neg_normals,
            grasps.scene_neg_object,
            SOURCE_SCENE_NEG,
        ),
        (grasps.neg_points, grasps.neg_normals, grasps.neg_object, SOURCE_NEG),
    ):
        vis = np.flatnonzero(_visible(tree, pts, radius_m))
        lab = np.zeros((len(vis), 8))
        lab[:, 0:3] = nrm[vis]
        msk = np.tile([1.0, 0.0, 1.0, 1.0], (len(vis), 1))
        points.append(pts[vis])
        labels.append(lab)
        masks.append(msk)
        rotations.append(np.zeros(len(vis), dtype=np.uint64))
        sources.append(np.full(len(vis), src))
        segments.append(obj[vis])

    return LabelledCloud(
        points_world=np.concatenate(points).astype(np.float32),
        labels=np.concatenate(labels).astype(np.float32),
        masks=np.concatenate(masks).astype(np.float32),
        source=np.concatenate(sources).astype(np.int8),
        segment=np.concatenate(segments).astype(np.int16),
        pos_index=seen.astype(np.int64),
        rotation_mask=np.concatenate(rotations),
    )
