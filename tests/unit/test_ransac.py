"""inference/ransac.py: a seeded plane search that finds the ground and repeats itself."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.inference.ransac import ransac_plane


def tilted_table(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A table plane tilted 20 deg (60 % of the points, 1 mm noise) under a box and clutter."""
    tilt = np.deg2rad(20.0)
    normal = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    u = np.array([1.0, 0.0, 0.0])
    v = np.cross(normal, u)
    ab = rng.uniform(-0.3, 0.3, size=(6000, 2))
    table = 0.8 * normal + ab[:, :1] * u + ab[:, 1:] * v + rng.normal(0, 0.001, (6000, 1)) * normal
    box = 0.8 * normal + rng.uniform(-0.05, 0.05, size=(2500, 3)) + 0.06 * normal
    clutter = rng.uniform(-0.5, 0.5, size=(1500, 3)) + np.array([0, 0, 0.5])
    plane = np.append(normal, -0.8)
    return np.concatenate([table, box, clutter]), plane


def test_it_finds_the_table_under_the_clutter() -> None:
    points, truth = tilted_table(np.random.default_rng(3))
    plane, count = ransac_plane(points, 0.005, 3, 1000, np.random.default_rng(0))
    plane = plane if plane @ truth > 0 else -plane
    assert np.linalg.norm(plane[:3]) == pytest.approx(1.0)
    assert np.degrees(np.arccos(min(1.0, plane[:3] @ truth[:3]))) < 1.0
    assert abs(plane[3] - truth[3]) < 0.003
    assert 5800 <= count <= 6300  # the table's points, not the box's or the clutter's


def test_the_same_seed_gives_the_same_plane_bit_for_bit() -> None:
    points, _ = tilted_table(np.random.default_rng(4))
    runs = [ransac_plane(points, 0.005, 3, 1000, np.random.default_rng(7)) for _ in range(3)]
    for plane, count in runs[1:]:
        np.testing.assert_array_equal(plane, runs[0][0])
        assert count == runs[0][1]


def test_it_stops_early_once_the_plane_is_certain() -> None:
    """The adaptive bound: with 60 % inliers far fewer than max_iterations hypotheses are
    drawn (the generator's state shows how many were)."""
    points, _ = tilted_table(np.random.default_rng(5))
    rng = np.random.default_rng(1)
    ransac_plane(points, 0.005, 3, 100_000, rng)
    drawn = np.random.default_rng(1)  # replays the draws chunk by chunk
    chunks = 0
    while chunks < 3125:  # 100,000 hypotheses
        drawn.integers(0, len(points), size=(32, 3))
        chunks += 1
        if drawn.bit_generator.state == rng.bit_generator.state:
            break
    assert chunks < 20  # tens of hypotheses, not 100,000


def test_degenerate_points_give_no_plane() -> None:
    same = np.zeros((50, 3))
    plane, count = ransac_plane(same, 0.005, 3, 100, np.random.default_rng(0))
    assert count == 0 and not plane.any()
