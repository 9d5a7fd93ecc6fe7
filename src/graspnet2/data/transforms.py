"""The paper's preprocessing (V): centre, scale by M, jitter, resample; and its inverse.

The network sees ``points = (points_world - centroid) / scale``: the cloud centred at its mean
(over all N points, before resampling) and divided by ``scale = M = 0.33``, so

    points_world = points * scale + centroid        (to_world)
    points       = (points_world - centroid) / scale (from_world)

with ``centroid`` in metres (world frame) and ``scale`` in metres per unit. Inference applies
:func:`normalize_cloud` to a real cloud and :func:`to_world` to the predicted grasp points.
Normal and rotation labels are unit vectors: translation and uniform scaling leave them as they
are, so they are carried over unchanged. Gaussian jitter of ``jitter_std_m`` metres (1 mm; that
is 0.001 / 0.33 after scaling) is added only in training, after resampling, so that duplicated
points become distinct. numpy only.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspnet2.data.augment import turn_sample
from graspnet2.data.errors import DataConfigError, SampleError
from graspnet2.data.rotation_bins import MAX_BINS, bin_masks
from graspnet2.data.schema import LABEL_NORMAL, LABEL_ROTATION, MASK_ROTATION, SceneSample
from graspnet2.validation import checked, frozen_config


@frozen_config(DataConfigError, types=True)
class PreprocessConfig:
    """Preprocessing of paper V.

    Attributes:
        num_points: points per sample after resampling (paper: 8192).
        scale_m: the scale factor M in metres (paper: 0.33).
        jitter_std_m: standard deviation of the training jitter in metres (paper: 1 mm).
        center: subtract the cloud's mean (paper: yes).
        keep_labelled: when subsampling a TRAINING sample, keep the category-positive points
            first (Q_b = 1 where the category is supervised), then the other grasp-labelled
            points (normal, rotation or score supervised), then draw the rest at random; a tier
            that overflows is drawn at random. On (the default for training) because uniform
            subsampling of a ~30k-point view to 8192 throws away about 3 in 4 of the rare
            supervised points; false gives the paper's uniform resampling. Validation and test
            samples are always resampled uniformly, so their metrics see the true class mix.
        window_m: side, metres, of the square xy window the training clouds span: the scene
            generator's tote crop (``camera.observe.tote_size_m``, paper: 200 mm). Training
            samples are already cropped to it, so it changes nothing here; it travels in the
            checkpoint with the rest, and inference feeds the network windows of this size
            (``inference/workspace.py``).
        rotation_bins: K: also give each point its rotation-bin targets, every bin of pi / K
            about n that holds a valid rotation of its set (``data/rotation_bins.py``), for a
            rotation head that classifies bins; None (the paper's regressed r) gives none.
        augment_turns: training only: turn each sample by a random multiple of 90 deg about
            the scene's vertical axis and mirror it with probability 1/2, its labels with it
            (``data/augment.py``): 8 views for each stored one. Off by default (the paper has
            none); it changes the random stream of the resampling when on.
    """

    num_points: int = checked(8192, ge=1)
    scale_m: float = checked(0.33, gt=0, unit="m")
    jitter_std_m: float = checked(0.001, ge=0, unit="m")
    center: bool = True
    keep_labelled: bool = True
    window_m: float = checked(0.2, gt=0, unit="m")
    rotation_bins: int | None = checked(None, ge=1, le=MAX_BINS)
    augment_turns: bool = False


@dataclass(frozen=True, eq=False)
class ProcessedSample:
    """One sample as the network sees it; rows of every array are aligned.

    Attributes:
        scene_id, view_index: the source sample.
        points: (P, 3) float32, normalised (centred, divided by ``scale``, jittered in training).
        labels: (P, 8) float32, rows of the source labels.
        masks: (P, 4) float32.
        source: (P,) int8 PointSource values.
        segment: (P,) int16 object index, -1 on the ground.
        index: (P,) int64 row of each point in the source sample (duplicates when N < P).
        centroid_world: (3,) float64, metres: the subtracted mean.
        scale: metres per unit (M).
        neighbourhoods: what a :class:`graspnet2.data.stream.NeighbourhoodProvider`
            computed from ``points`` (the network's neighbourhood indices), or None.
        rotation_bins: (P,) int64 bin masks (``PreprocessConfig.rotation_bins``), or None.
        num_rotation_bins: K of those masks, or None.
    """

    scene_id: str
    view_index: int
    points: np.ndarray
    labels: np.ndarray
    masks: np.ndarray
    source: np.ndarray
    segment: np.ndarray
    index: np.ndarray
    centroid_world: np.ndarray
    scale: float
    neighbourhoods: Any = None
    rotation_bins: np.ndarray | None = None
    num_rotation_bins: int | None = None

    @property
    def key(self) -> str:
        """``{scene_id}_{view_index:02d}``: the key of the sample it came from."""
        return f"{self.scene_id}_{self.view_index:02d}"


def normalize_cloud(
    points_world: np.ndarray, *, scale_m: float, center: bool = True
) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre a cloud at its mean and divide by ``scale_m``.

    Args:
        points_world: (N, 3) metres, N >= 1, finite.
        scale_m: M, metres per unit.
        center: subtract the mean (else the centroid is 0).

    Returns:
        points (N, 3) float64, centroid_world (3,) float64 metres, scale (= scale_m).

    Raises:
        SampleError: for an empty cloud or NaN/infinite coordinates.
    """
    pts = np.asarray(points_world, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SampleError(f"a point cloud must have shape (N, 3), got {pts.shape}")
    if pts.shape[0] == 0:
        raise SampleError("the point cloud is empty (N = 0): nothing to normalise")
    if not np.all(np.isfinite(pts)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(pts), axis=1)))
        raise SampleError(f"the point cloud has {bad} points with NaN or infinite coordinates")
    centroid = pts.mean(axis=0) if center else np.zeros(3)
    return (pts - centroid) / scale_m, centroid, float(scale_m)


def to_world(points: Any, centroid_world: Any, scale: Any) -> Any:
    """Undo the normalisation: ``points * scale + centroid_world``.

    Works on numpy arrays and torch tensors alike, single or batched.

    Args:
        points: (..., P, 3) normalised points.
        centroid_world: (..., 3) metres.
        scale: scalar or (...,) metres per unit.

    Returns:
        (..., P, 3) world-frame points in metres.
    """
    centroid, scale = _broadcastable(centroid_world, scale)
    return points * scale + centroid


def from_world(points_world: Any, centroid_world: Any, scale: Any) -> Any:
    """The normalisation with a given transform: ``(points_world - centroid_world) / scale``.

    Shapes as :func:`to_world`; its exact inverse.
    """
    centroid, scale = _broadcastable(centroid_world, scale)
    return (points_world - centroid) / scale


def _broadcastable(centroid_world: Any, scale: Any) -> tuple[Any, Any]:
    if not hasattr(centroid_world, "ndim"):
        centroid_world = np.asarray(centroid_world, dtype=np.float64)
    if np.ndim(scale) > 0:
        scale = scale[..., None, None]
    return centroid_world[..., None, :], scale


def resample_indices(
    num_available: int,
    num_points: int,
    rng: np.random.Generator,
    keep: np.ndarray | None = None,
) -> np.ndarray:
    """Rows to take so that a cloud of ``num_available`` points has ``num_points``.

    Without replacement when ``num_available >= num_points`` (a random subset); otherwise every
    point once plus ``num_points - num_available`` drawn with replacement, so no point (the few
    grasp points included) is lost. Returned in random order.

    With ``keep`` (rows that must survive a subsampling: a boolean mask, or integer priority
    tiers where higher survives first), rows are taken tier by tier from the highest, and the
    tier that does not fit entirely is drawn at random.

    Returns:
        (num_points,) int64.

    Raises:
        SampleError: when ``num_available`` is 0.
    """
    if num_available <= 0:
        raise SampleError("cannot resample an empty point cloud (N = 0)")
    if keep is not None and num_available > num_points and np.any(keep):
        tiers = np.asarray(keep).astype(np.int64).reshape(-1)
        chosen: list[np.ndarray] = []
        room = num_points
        for tier in sorted(np.unique(tiers).tolist(), reverse=True):
            rows = np.flatnonzero(tiers == tier)
            if len(rows) > room:
                rows = rng.choice(rows, size=room, replace=False)
            chosen.append(rows)
            room -= len(rows)
            if room == 0:
                break
        return rng.permutation(np.concatenate(chosen)).astype(np.int64)
    if num_available >= num_points:
        return rng.choice(num_available, size=num_points, replace=False).astype(np.int64)
    extra = rng.integers(0, num_available, size=num_points - num_available)
    index = np.concatenate([np.arange(num_available), extra]).astype(np.int64)
    return rng.permutation(index)


#: the cell a point's sampling priority is hashed from: finer than any sensor's spacing, so
#: distinct points get independent priorities
PRIORITY_CELL_M = 1e-4
_MIX = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9))


def stable_resample_indices(
    points_m: np.ndarray, num_points: int, rng: np.random.Generator
) -> np.ndarray:
    """:func:`resample_indices` for evaluation: a subset chosen by each point's position.

    A random subset of N points is redrawn entirely when N changes by one, so a point added
    or removed anywhere (more ground around the pile, a second object, sensor noise at the
    border of the window) changed every point the network saw, and with them the grasps near
    the category threshold (measured: the top-5 grasps of a pile moved 17-30 mm when ground
    was added outside its window). Here each point keeps a pseudo-random priority hashed from
    its ``PRIORITY_CELL_M`` cell (salted by ``rng``) and the ``num_points`` highest are taken,
    in priority order: a point gained or lost displaces at most one row. The subset is as
    uniform as a random one. Fewer points than ``num_points``: :func:`resample_indices`.

    Args:
        points_m: (N, 3) points in metres, in a frame that does not move with the cloud's
            content (the scene or world frame, not a centred one).
        num_points: rows to return.
        rng: the salt of the priorities (one draw), and the repeats of a small cloud.

    Returns:
        (num_points,) int64.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if len(pts) <= num_points:
        return resample_indices(len(pts), num_points, rng)
    cells = np.floor(pts / PRIORITY_CELL_M).astype(np.int64).view(np.uint64)
    h = np.uint64(rng.integers(0, 2**63)) ^ (cells[:, 0] * _MIX[0])
    h ^= cells[:, 1] * _MIX[1]
    h ^= cells[:, 2] * _MIX[2]
    # splitmix64's finaliser: neighbouring cells get unrelated priorities
    h ^= h >> np.uint64(30)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    chosen = np.argpartition(h, num_points - 1)[:num_points]
    return chosen[np.argsort(h[chosen], kind="stable")].astype(np.int64)


def supervision_tiers(labels: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """(N,) int8 subsampling priority: 2 category-positive, 1 other grasp-labelled, 0 rest.

    "Grasp-labelled" means a normal, rotation or score mask (the category mask alone is the
    ground's and says nothing about grasps).
    """
    positive = (masks[:, 2] > 0) & (labels[:, 6] > 0.5)
    labelled = np.any(masks[:, [0, 1, 3]] > 0, axis=1)
    return np.where(positive, 2, np.where(labelled, 1, 0)).astype(np.int8)


def preprocess(
    sample: SceneSample, config: PreprocessConfig, rng: np.random.Generator, train: bool
) -> ProcessedSample:
    """Centre, scale, resample and (``train`` only) jitter one sample (paper V).

    Args:
        sample: the stored sample.
        config: preprocessing values.
        rng: source of the resampling and the jitter; seed it per sample for reproducibility
            (:func:`sample_rng`).
        train: add the jitter (and the turns of ``augment_turns``).

    Returns:
        ProcessedSample with ``config.num_points`` aligned rows.

    Raises:
        SampleError: for an empty cloud or non-finite points.
    """
    if train and config.augment_turns:
        sample = turn_sample(sample, int(rng.integers(4)), bool(rng.integers(2)))
    normalized, centroid, scale = normalize_cloud(
        sample.points_world, scale_m=config.scale_m, center=config.center
    )
    keep = (
        supervision_tiers(sample.labels, sample.masks) if train and config.keep_labelled else None
    )
    if train:
        index = resample_indices(normalized.shape[0], config.num_points, rng, keep)
    else:  # the predictor's: the same points wherever the rest of the cloud changes
        index = stable_resample_indices(sample.points_world, config.num_points, rng)
    points = normalized[index]
    if train and config.jitter_std_m > 0:
        points = points + rng.normal(0.0, config.jitter_std_m / scale, size=points.shape)
    bins = None
    if config.rotation_bins is not None:
        labels = sample.labels[index]
        sets = None if sample.rotation_mask is None else sample.rotation_mask[index]
        bins = bin_masks(
            labels[:, LABEL_NORMAL],
            labels[:, LABEL_ROTATION],
            sets,
            sample.masks[index, MASK_ROTATION] > 0,
            int(sample.meta.get("num_rotations", 1)) if sets is not None else 1,
            config.rotation_bins,
        )
    return ProcessedSample(
        scene_id=sample.scene_id,
        view_index=sample.view_index,
        points=points.astype(np.float32),
        labels=sample.labels[index],
        masks=sample.masks[index],
        source=sample.point_source[index],
        segment=sample.segment_id[index],
        index=index,
        centroid_world=centroid,
        scale=scale,
        rotation_bins=bins,
        num_rotation_bins=config.rotation_bins,
    )


def sample_rng(seed: int, key: str, epoch: int = 0) -> np.random.Generator:
    """A generator for one sample in one epoch, independent of worker count and order.

    Args:
        seed: the base seed.
        key: the sample key (``SceneSample.key``).
        epoch: the training epoch; pass 0 for evaluation so every epoch sees the same points.
    """
    return np.random.default_rng(np.random.SeedSequence([seed, epoch, zlib.crc32(key.encode())]))
