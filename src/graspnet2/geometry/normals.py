"""Surface normals of a point cloud by PCA of each point's neighbourhood (the one estimator).

The normal at a point is the eigenvector of the smallest eigenvalue of the covariance of its
nearest cloud points (at most ``k``, optionally within a radius). :func:`pca_normals` (the
network's refinement, radius-bounded, with a validity test) and :func:`oriented_normals` (the
sampling baselines, k nearest, turned towards a viewpoint) are both
:func:`neighbourhood_pca`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class NeighbourhoodPCA:
    """The neighbourhood fit at K query points.

    Attributes:
        normals: (K, 3) unit eigenvectors of the smallest eigenvalue (unoriented).
        eigenvalues: (K, 3) ascending eigenvalues of the neighbours' scatter matrix, m^2.
        count: (K,) neighbours used (within the radius).
    """

    normals: np.ndarray
    eigenvalues: np.ndarray
    count: np.ndarray


def neighbourhood_pca(
    tree: cKDTree,
    cloud: np.ndarray,
    points: np.ndarray,
    k: int,
    radius_m: float = math.inf,
) -> NeighbourhoodPCA:
    """PCA of the (at most ``k``) points of ``cloud`` within ``radius_m`` of each of ``points``.

    Args:
        tree: a k-d tree of ``cloud``.
        cloud: (M, 3) points, metres.
        points: (K, 3) query points, metres.
        k: neighbours per query (a query point of the cloud is its own first neighbour).
        radius_m: neighbours farther away are left out (default: none are).
    """
    K = len(points)
    dist, idx = tree.query(points, k=k, distance_upper_bound=radius_m)
    dist, idx = dist.reshape(K, k), idx.reshape(K, k)
    valid_nb = np.isfinite(dist)
    count = valid_nb.sum(axis=1)
    nb = cloud[np.where(valid_nb, idx, 0)]  # (K, k, 3); invalid rows are weighted out
    w = valid_nb.astype(np.float64)[..., None]
    mean = (nb * w).sum(axis=1) / np.maximum(count, 1)[:, None]
    centred = (nb - mean[:, None, :]) * w
    cov = np.einsum("kni,knj->kij", centred, centred)
    evals, evecs = np.linalg.eigh(cov)
    return NeighbourhoodPCA(evecs[:, :, 0], evals, count)


def pca_normals(
    tree: cKDTree,
    cloud: np.ndarray,
    points: np.ndarray,
    radius_m: float,
    max_neighbors: int = 24,
    min_neighbors: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (K, 3) of ``cloud`` at ``points`` (unoriented) and which are valid (K,).

    A normal is the eigenvector of the smallest eigenvalue of the covariance of the (at most
    ``max_neighbors``) cloud points within ``radius_m``; it is invalid with fewer than
    ``min_neighbors`` neighbours or when the neighbourhood is not flat (smallest eigenvalue
    over 30 % of the middle one: an edge or a corner).
    """
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    fit = neighbourhood_pca(tree, cloud, points, min(max_neighbors, len(cloud)), radius_m)
    evals = fit.eigenvalues
    flat = evals[:, 0] <= 0.3 * np.maximum(evals[:, 1], 1e-18)
    return fit.normals, (fit.count >= min_neighbors) & flat


def oriented_normals(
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
        k: neighbours per point (including itself; at least 3).
        viewpoint: (3,) e.g. the camera centre; a normal points to its side of the surface.
        tree: a k-d tree of ``points`` (built when None).

    Returns:
        (Q, 3) unit normals.
    """
    tree = tree if tree is not None else cKDTree(points)
    k = int(min(max(k, 3), len(points)))
    n = neighbourhood_pca(tree, points, points[query], k).normals
    flip = np.sum(n * (np.asarray(viewpoint, np.float64) - points[query]), axis=1) < 0
    n[flip] *= -1.0
    return n
