"""A seeded RANSAC plane search that gives the same plane on every run.

open3d's ``segment_plane`` is multithreaded, and its hypotheses are drawn in an order that
depends on thread timing: with the same seed it returns different planes from run to run
(isl-org/Open3D#7270; measured here: a real capture gave 18 grasps beside a clutter
evaluation and 17 on a quiet machine). :func:`ransac_plane` draws every hypothesis from one
``numpy.random.Generator`` and scores them in fixed-size chunks, stopping once enough
hypotheses were tried for the best inlier fraction found (the same adaptive bound open3d
uses), so the result is a function of the points and the seed alone.
"""

from __future__ import annotations

import math

import numpy as np

#: hypotheses scored per batch (a (CHUNK, N) distance matrix at a time)
_CHUNK = 32


def ransac_plane(
    points: np.ndarray,
    distance_m: float,
    sample_size: int,
    max_iterations: int,
    rng: np.random.Generator,
    probability: float = 0.9999,
) -> tuple[np.ndarray, int]:
    """The plane with the most points within ``distance_m``, by RANSAC.

    Args:
        points: (N, 3) metres, N >= ``sample_size``.
        distance_m: inlier distance.
        sample_size: points per hypothesis (3 or more; a least-squares plane through them).
        max_iterations: at most this many hypotheses.
        rng: draws the hypotheses.
        probability: stop once a better plane would have been drawn with this probability
            (``log(1 - p) / log(1 - w^n)`` hypotheses for the best inlier fraction w so far).

    Returns:
        plane (4,) (a, b, c, d) with unit (a, b, c), a x + b y + c z + d = 0, and its number
        of inliers (0 and a zero plane when every hypothesis was degenerate).
    """
    pts = np.asarray(points, dtype=np.float64)
    best, best_count = np.zeros(4), 0
    needed, done = max_iterations, 0
    while done < min(needed, max_iterations):
        k = min(_CHUNK, max_iterations - done)
        samples = pts[rng.integers(0, len(pts), size=(k, sample_size))]
        centre = samples.mean(axis=1)
        # the normal: the right singular vector of the smallest singular value
        normal = np.linalg.svd(samples - centre[:, None], full_matrices=False)[2][:, -1]
        spread = np.linalg.norm(samples - centre[:, None], axis=2).max(axis=1)
        offset = -np.einsum("kj,kj->k", normal, centre)
        counts = (np.abs(pts @ normal.T + offset) < distance_m).sum(axis=0)
        counts[spread < distance_m] = 0  # repeated or clustered points: no plane
        i = int(np.argmax(counts))
        if counts[i] > best_count:
            best, best_count = np.append(normal[i], offset[i]), int(counts[i])
            w = best_count / len(pts)
            miss = 1.0 - w**sample_size
            needed = 0 if miss <= 0 else math.ceil(math.log(1 - probability) / math.log(miss))
        done += k
    return best, best_count
