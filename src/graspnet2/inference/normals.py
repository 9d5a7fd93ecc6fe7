"""Surface normals of the observed cloud, to refine the network's approach vectors.

The label approach vector n is the outward surface normal at p (``geometry/grasp.py``). A
local plane fit (PCA of the neighbours within a few millimetres) recovers it from the
camera's cloud far better than the network regresses it: on the YCB and random_urdfs test
views the PCA normal of the observed cloud is within 2.5 deg (median) of the label n at a
3-4 mm radius, against a validation error of about 30 deg for the network's regressed n
(docs/evaluation.md). :func:`refine_normals` keeps the network's side of the surface and
replaces its direction by the fit where the fit is well conditioned and agrees roughly. The
fit is :func:`graspnet2.geometry.normals.pca_normals`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.normals import pca_normals


def refine_normals(
    tree: cKDTree,
    cloud: np.ndarray,
    points: np.ndarray,
    normals_pred: np.ndarray,
    radius_m: float = 0.004,
    max_angle_deg: float = 60.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The predicted normals replaced by the cloud's where the fit is valid and within
    ``max_angle_deg`` of the prediction (up to sign; the prediction picks the side).

    Returns:
        (K, 3) unit normals and (K,) bool: which were replaced.
    """
    fit, valid = pca_normals(tree, cloud, points, radius_m)
    if not len(fit):
        return normals_pred.copy(), valid
    sign = np.sign(np.einsum("ki,ki->k", fit, normals_pred))
    sign[sign == 0] = 1.0
    fit = fit * sign[:, None]
    cos = np.einsum("ki,ki->k", fit, normals_pred) / np.maximum(
        np.linalg.norm(normals_pred, axis=1), 1e-12
    )
    use = valid & (cos >= np.cos(np.radians(max_angle_deg)))
    out = normals_pred.copy()
    out[use] = fit[use]
    return out, use
