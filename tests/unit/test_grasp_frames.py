"""Grasp (p, n, r, d) <-> T_obj_grasp: round trips, orthogonality, symmetry r ~ -r, frames."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.exceptions import GraspFrameError
from graspnet2.geometry import (
    GraspBatch,
    canonical_opening,
    opening_angle_rad,
    orthogonalize_opening,
)
from tests.conftest import random_rotation


def _random_grasps(rng: np.random.Generator, k: int = 64) -> GraspBatch:
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return GraspBatch.create(
        rng.normal(size=(k, 3)) * 0.1, n, rng.normal(size=(k, 3)), rng.uniform(0, 0.04, k)
    )


def test_create_orthogonalises_and_normalises(rng: np.random.Generator) -> None:
    g = _random_grasps(rng)
    assert np.allclose(np.linalg.norm(g.approach, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(g.opening, axis=1), 1.0)
    assert np.allclose(np.sum(g.approach * g.opening, axis=1), 0.0, atol=1e-12)


def test_pose_round_trip_batched(rng: np.random.Generator) -> None:
    g = _random_grasps(rng)
    T = g.poses()
    assert T.shape == (len(g), 4, 4)
    R = T[:, :3, :3]
    assert np.allclose(np.einsum("kji,kjl->kil", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    back = GraspBatch.from_poses(T, g.depth)
    for name in ("points", "approach", "opening", "depth"):
        assert np.allclose(getattr(back, name), getattr(g, name), atol=1e-12)


def test_pose_convention_fingertips_and_axes() -> None:
    g = GraspBatch.create(np.zeros((1, 3)), [[0, 0, 1.0]], [[1.0, 0, 0]], 0.03)
    T = g.poses()[0]
    assert np.allclose(T[:3, 3], [0, 0, -0.03])  # fingertips at p - d n
    assert np.allclose(T[:3, 2], [0, 0, -1])  # approach axis z = -n
    assert np.allclose(T[:3, 0], [1, 0, 0])  # closing axis x = r


def test_opening_symmetry(rng: np.random.Generator) -> None:
    g = _random_grasps(rng)
    flipped = GraspBatch.create(g.points, g.approach, -g.opening, g.depth)
    assert np.allclose(canonical_opening(g.opening), canonical_opening(flipped.opening))
    assert np.allclose(g.canonical().poses(), flipped.canonical().poses())
    assert np.allclose(opening_angle_rad(g.opening, flipped.opening), 0.0, atol=1e-7)
    ortho = np.cross(g.approach, g.opening)
    assert np.allclose(opening_angle_rad(g.opening, ortho), np.pi / 2)


def test_transform_commutes_with_poses(rng: np.random.Generator) -> None:
    g = _random_grasps(rng)
    T_new_obj = np.eye(4)
    T_new_obj[:3, :3] = random_rotation(rng)
    T_new_obj[:3, 3] = rng.normal(size=3)
    assert np.allclose(g.transformed(T_new_obj).poses(), T_new_obj @ g.poses(), atol=1e-12)


def test_bad_inputs_raise() -> None:
    with pytest.raises(GraspFrameError, match="parallel"):
        orthogonalize_opening(np.array([[0, 0, 1.0]]), np.array([[0, 0, 2.0]]))
    with pytest.raises(GraspFrameError, match="NaN"):
        GraspBatch.create([[np.nan, 0, 0]], [[0, 0, 1.0]], [[1.0, 0, 0]], 0.0)
    with pytest.raises(GraspFrameError, match="shape"):
        GraspBatch.create(np.zeros((2, 2)), [[0, 0, 1.0]], [[1.0, 0, 0]], 0.0)
    with pytest.raises(GraspFrameError, match="orthonormal"):
        GraspBatch.from_poses(2 * np.eye(4)[None], 0.0)
