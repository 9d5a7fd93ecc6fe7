"""The evaluation subsampling: a subset that depends on each point's position, not on N."""

from __future__ import annotations

import numpy as np

from graspnet2.data.transforms import resample_indices, stable_resample_indices


def cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], size=(n, 3))


def test_points_added_elsewhere_leave_the_subset_as_it_was() -> None:
    pts = cloud(np.random.default_rng(0), 20000)
    extra = cloud(np.random.default_rng(1), 200) + [0.3, 0.0, 0.0]  # beyond the pile
    before = stable_resample_indices(pts, 4096, np.random.default_rng(7))
    after = stable_resample_indices(np.concatenate([pts, extra]), 4096, np.random.default_rng(7))
    kept = np.intersect1d(before, after[after < len(pts)])
    # each added point displaces at most one chosen row
    assert len(kept) >= 4096 - 200
    # ... where a random subset keeps only the overlap of two independent draws (~20 %)
    a = resample_indices(len(pts), 4096, np.random.default_rng(7))
    b = resample_indices(len(pts) + 200, 4096, np.random.default_rng(7))
    assert len(np.intersect1d(a, b)) < 0.3 * 4096
    # the same points in another order: the same points chosen
    order = np.random.default_rng(2).permutation(len(pts))
    again = stable_resample_indices(pts[order], 4096, np.random.default_rng(7))
    np.testing.assert_array_equal(np.sort(order[again]), np.sort(before))


def test_the_subset_is_uniform_distinct_and_salted() -> None:
    pts = cloud(np.random.default_rng(3), 30000)
    index = stable_resample_indices(pts, 8192, np.random.default_rng(0))
    assert index.dtype == np.int64 and len(np.unique(index)) == 8192
    # every octant of the box holds its share (1/8 of 8192 = 1024, binomial sd ~30)
    octant = (pts[index] > [0.0, 0.0, 0.05]) @ [1, 2, 4]
    assert np.all(np.abs(np.bincount(octant, minlength=8) - 1024) < 150)
    other = stable_resample_indices(pts, 8192, np.random.default_rng(1))
    assert len(np.intersect1d(index, other)) < 0.4 * 8192  # another seed, another subset
    np.testing.assert_array_equal(
        index, stable_resample_indices(pts, 8192, np.random.default_rng(0))
    )


def test_a_small_cloud_keeps_every_point() -> None:
    pts = cloud(np.random.default_rng(4), 300)
    index = stable_resample_indices(pts, 1024, np.random.default_rng(0))
    assert len(index) == 1024 and set(index.tolist()) == set(range(300))
