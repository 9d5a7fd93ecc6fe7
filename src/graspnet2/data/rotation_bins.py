"""Rotation bins: every valid rotation of a labelled point as a set of angle bins about n.

A point's rotation set (``SceneSample.rotation_mask``, data/schema.py) says which rotations of
its label r about n hold: bit j is r turned by j pi / N_r. For a classification head over K
bins of pi / K each (r and -r are one grasp of a symmetric gripper, so half a turn), a point's
target is every bin that holds a valid rotation (multi-label, as GraspNet-baseline classifies
its in-plane angles). Angles are measured from the tangent frame of the LABEL normal
(``geometry/tangent.py``, the frame single-object planning sweeps in), so bin b of a point
is the same direction in every view; at inference the predicted normal's frame decodes the
chosen bin (:func:`bin_openings`).

The targets are K-bit masks per point (:func:`bin_masks`, int64; K <= 63), cheap to carry
through the data pipeline; :func:`bin_targets` expands them to (N, K) {0, 1}.
"""

from __future__ import annotations

import numpy as np

from graspnet2.data.errors import SampleError
from graspnet2.geometry.tangent import angles_about, openings_at

#: at most this many bins fit the int64 bin masks
MAX_BINS = 63


def _check_bins(num_bins: int) -> None:
    if not 1 <= int(num_bins) <= MAX_BINS:
        raise SampleError(f"num_bins must be in [1, {MAX_BINS}], got {num_bins}")


def bin_of(angles: np.ndarray, num_bins: int) -> np.ndarray:
    """(...) int64 bin of angles in radians (any value: taken mod pi)."""
    _check_bins(num_bins)
    a = np.mod(np.asarray(angles, dtype=np.float64), np.pi)
    return np.minimum((a * num_bins / np.pi).astype(np.int64), num_bins - 1)


def bin_masks(
    normals: np.ndarray,
    openings: np.ndarray,
    rotation_mask: np.ndarray | None,
    valid: np.ndarray,
    num_rotations: int,
    num_bins: int,
) -> np.ndarray:
    """(N,) int64: bit b set when bin b holds a valid rotation of the point.

    Args:
        normals: (N, 3) label normals n (unit where ``valid``).
        openings: (N, 3) label opening vectors r.
        rotation_mask: (N,) uint64 rotation sets relative to r (bit j: r turned by
            j pi / N_r), or None (shards made before the rotation sets): r alone.
        valid: (N,) bool, the points with a rotation label (m_rotation = 1); 0 elsewhere.
        num_rotations: N_r of the sets (``meta["num_rotations"]``).
        num_bins: K.

    Raises:
        SampleError: bad bin or rotation counts, or a valid point whose set lacks r itself.
    """
    _check_bins(num_bins)
    valid = np.asarray(valid, dtype=bool)
    out = np.zeros(len(valid), dtype=np.int64)
    rows = np.flatnonzero(valid)
    if not len(rows):
        return out
    if not 1 <= int(num_rotations) <= 64:
        raise SampleError(f"num_rotations must be in [1, 64], got {num_rotations}")
    base = angles_about(np.asarray(normals)[rows], np.asarray(openings)[rows])  # (M,)
    if rotation_mask is None:
        bits = np.zeros((len(rows), num_rotations), dtype=bool)
        bits[:, 0] = True
    else:
        mask = np.asarray(rotation_mask, dtype=np.uint64)[rows]
        shifts = np.arange(num_rotations, dtype=np.uint64)
        bits = ((mask[:, None] >> shifts[None, :]) & np.uint64(1)).astype(bool)
        if not bits[:, 0].all():
            raise SampleError("a point with a rotation label has a rotation set without r itself")
    angles = base[:, None] + np.pi * np.arange(num_rotations)[None, :] / num_rotations
    weights = np.left_shift(np.int64(1), bin_of(angles, num_bins))
    out[rows] = np.bitwise_or.reduce(np.where(bits, weights, 0), axis=1)
    return out


def bin_targets(masks: np.ndarray, num_bins: int) -> np.ndarray:
    """(N, K) float32 {0, 1} targets from (N,) int64 bin masks."""
    _check_bins(num_bins)
    m = np.asarray(masks, dtype=np.int64)
    return ((m[:, None] >> np.arange(num_bins)[None, :]) & 1).astype(np.float32)


def bin_openings(normals: np.ndarray, bins: np.ndarray, num_bins: int) -> np.ndarray:
    """(N, 3) unit opening vectors at the centres of the chosen bins about each normal."""
    _check_bins(num_bins)
    centres = (np.asarray(bins, dtype=np.float64) + 0.5) * np.pi / num_bins
    return openings_at(normals, centres)
