"""Cloud normals that refine the network's approach vectors (inference/normals.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.geometry.normals import pca_normals
from graspnet2.inference.normals import refine_normals


def _plane(rng: np.random.Generator, normal: np.ndarray, n: int = 4000) -> np.ndarray:
    normal = normal / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    ab = rng.uniform(-0.05, 0.05, size=(n, 2))
    return ab[:, :1] * u + ab[:, 1:] * v


def test_plane_normal_is_recovered_up_to_sign() -> None:
    rng = np.random.default_rng(0)
    normal = np.array([0.3, -0.2, 0.93])
    normal /= np.linalg.norm(normal)
    cloud = _plane(rng, normal)
    tree = cKDTree(cloud)
    fit, valid = pca_normals(tree, cloud, cloud[:50], radius_m=0.005)
    assert valid.all()
    assert np.all(np.abs(fit @ normal) > 0.999)


def test_refine_keeps_the_predicted_side_and_rejects_large_disagreement() -> None:
    rng = np.random.default_rng(1)
    cloud = _plane(rng, np.array([0.0, 0.0, 1.0]))
    tree = cKDTree(cloud)
    p = cloud[:3]
    tilt = np.radians(40.0)
    pred = np.array(
        [
            [np.sin(tilt), 0.0, np.cos(tilt)],  # 40 deg off, above: snapped to +z
            [0.0, np.sin(tilt), -np.cos(tilt)],  # 40 deg off, below: snapped to -z
            [1.0, 0.0, 0.05],  # 87 deg off: kept as predicted
        ]
    )
    out, used = refine_normals(tree, cloud, p, pred, radius_m=0.005, max_angle_deg=60.0)
    assert used.tolist() == [True, True, False]
    np.testing.assert_allclose(np.abs(out[:2, 2]), 1.0, atol=1e-3)
    assert out[0, 2] > 0 and out[1, 2] < 0
    np.testing.assert_array_equal(out[2], pred[2])


def test_edges_and_sparse_neighbourhoods_are_not_refined() -> None:
    rng = np.random.default_rng(2)
    # a 90 degree edge: two half planes meeting along the x axis
    a = _plane(rng, np.array([0.0, 0.0, 1.0]))
    a = a[a[:, 1] > 0]
    b = _plane(rng, np.array([0.0, 1.0, 0.0]))
    b = b[b[:, 2] < 0]
    cloud = np.concatenate([a, b])
    tree = cKDTree(cloud)
    _, valid = pca_normals(tree, cloud, np.array([[0.0, 0.0, 0.0]]), radius_m=0.006)
    assert not valid[0]
    _, valid = pca_normals(tree, cloud, np.array([[1.0, 1.0, 1.0]]), radius_m=0.006)
    assert not valid[0]  # nothing within the radius
