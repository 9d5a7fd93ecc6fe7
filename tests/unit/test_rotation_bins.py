"""Rotation bins from rotation sets: the label r's own bin, r and -r alike, the labelling's
sweep angles, and decoding a bin back to an opening vector."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.data.errors import SampleError
from graspnet2.data.rotation_bins import bin_masks, bin_of, bin_openings, bin_targets
from graspnet2.geometry.tangent import angles_about, tangent_frames
from graspnet2.labelling.sweep import opening_vectors, rotation_angles, tangent_basis


def _random_frames(rng, n):
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    e1, e2 = tangent_frames(normals)
    phi = rng.uniform(0, 2 * np.pi, n)
    openings = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    return normals, openings


def test_tangent_frames_are_the_planners_and_right_handed() -> None:
    rng = np.random.default_rng(0)
    normals, _ = _random_frames(rng, 200)
    normals[:5] = [[1, 0, 0], [0, 0, 1], [-1, 0, 0], [0.95, 0.31, 0], [0, 1, 0]]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    e1, e2 = tangent_frames(normals)
    for i in range(len(normals)):
        a, b = tangent_basis(normals[i])
        np.testing.assert_allclose(e1[i], a, atol=1e-15)
        np.testing.assert_allclose(e2[i], b, atol=1e-15)
    np.testing.assert_allclose(np.cross(e1, e2), normals, atol=1e-12)


def test_the_label_r_is_in_its_own_bin_and_minus_r_in_the_same() -> None:
    rng = np.random.default_rng(1)
    normals, openings = _random_frames(rng, 500)
    valid = np.ones(500, bool)
    alone = np.ones(500, dtype=np.uint64)  # bit 0: r itself
    own = bin_masks(normals, openings, alone, valid, 36, 12)
    flipped = bin_masks(normals, -openings, alone, valid, 36, 12)
    np.testing.assert_array_equal(own, flipped)
    expected = np.left_shift(1, bin_of(angles_about(normals, openings), 12))
    np.testing.assert_array_equal(own, expected)
    # shards without rotation sets: the same, r alone
    np.testing.assert_array_equal(bin_masks(normals, openings, None, valid, 36, 12), own)


def test_bins_follow_the_planners_sweep_angles() -> None:
    # rotation k of the sweep is theta_k = pi k / 36 from e1: with r = rotation 0 and the set
    # {0, 4, 17}, the bins (15 degrees each) are floor(k / 3) = {0, 1, 5}
    n = np.array([[0.2, -0.3, 0.93]])
    n /= np.linalg.norm(n)
    r = opening_vectors(n[0], rotation_angles(36))[[0]]
    mask = np.array([(1 << 0) | (1 << 4) | (1 << 17)], dtype=np.uint64)
    got = bin_masks(n, r, mask, np.array([True]), 36, 12)
    assert got[0] == (1 << 0) | (1 << 1) | (1 << 5)
    targets = bin_targets(got, 12)
    assert targets.shape == (1, 12) and targets[0].nonzero()[0].tolist() == [0, 1, 5]
    # every rotation valid: every bin
    full = np.array([(1 << 36) - 1], dtype=np.uint64)
    assert bin_masks(n, r, full, np.array([True]), 36, 12)[0] == (1 << 12) - 1


def test_unlabelled_points_have_no_bins_and_a_set_without_r_is_refused() -> None:
    rng = np.random.default_rng(2)
    normals, openings = _random_frames(rng, 4)
    valid = np.array([True, False, True, False])
    mask = np.array([1, 0, 3, 0], dtype=np.uint64)
    got = bin_masks(normals, openings, mask, valid, 36, 12)
    assert got[1] == got[3] == 0 and got[0] and got[2]
    with pytest.raises(SampleError, match="without r itself"):
        bin_masks(normals, openings, np.array([2, 0, 1, 0], np.uint64), valid, 36, 12)
    with pytest.raises(SampleError, match="num_bins"):
        bin_masks(normals, openings, mask, valid, 36, 64)


def test_a_bin_decodes_to_an_opening_within_half_a_bin() -> None:
    rng = np.random.default_rng(3)
    normals, openings = _random_frames(rng, 300)
    bins = bin_of(angles_about(normals, openings), 12)
    decoded = bin_openings(normals, bins, 12)
    np.testing.assert_allclose(np.linalg.norm(decoded, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose((decoded * normals).sum(1), 0.0, atol=1e-12)
    cos = np.abs((decoded * openings).sum(1))  # r and -r alike
    assert np.all(np.degrees(np.arccos(np.clip(cos, -1, 1))) <= 7.5 + 1e-9)


def test_preprocess_and_collate_carry_the_bins_of_the_kept_points() -> None:
    import dataclasses

    from graspnet2.data.datamodule import collate_scenes
    from graspnet2.data.schema import LABEL_NORMAL, LABEL_ROTATION, MASK_ROTATION
    from graspnet2.data.synthetic import random_scene_sample
    from graspnet2.data.transforms import PreprocessConfig, preprocess

    sample = random_scene_sample(np.random.default_rng(0), num_objects=2, num_grasps=6)
    labelled = sample.masks[:, MASK_ROTATION] > 0
    assert labelled.any()
    sets = np.where(labelled, np.uint64(1) | np.uint64(1 << 9), np.uint64(0)).astype(np.uint64)
    sample = dataclasses.replace(
        sample, rotation_mask=sets, meta={**sample.meta, "num_rotations": 36}
    )
    config = PreprocessConfig(num_points=256, rotation_bins=12)
    out = preprocess(sample, config, np.random.default_rng(1), train=True)
    rows = out.index
    expected = bin_masks(
        sample.labels[rows, LABEL_NORMAL],
        sample.labels[rows, LABEL_ROTATION],
        sets[rows],
        labelled[rows],
        36,
        12,
    )
    np.testing.assert_array_equal(out.rotation_bins, expected)
    # r and r turned by 45 degrees: bins 3 apart (mod 12), on the labelled points only
    on = labelled[rows]
    assert np.all(np.bitwise_count(out.rotation_bins[on].astype(np.uint64)) == 2)
    assert np.all(out.rotation_bins[~on] == 0)
    batch = collate_scenes([out, out])
    assert batch.rotation_bins is not None and tuple(batch.rotation_bins.shape) == (2, 256)
    assert batch.to("cpu").rotation_bins is not None
    # without the setting: no bins anywhere
    plain = preprocess(sample, PreprocessConfig(num_points=256), np.random.default_rng(1), True)
    assert plain.rotation_bins is None and collate_scenes([plain]).rotation_bins is None
    with pytest.raises(Exception, match="with and without rotation bins"):
        collate_scenes([out, plain])
    with pytest.raises(Exception, match="rotation_bins must be in"):
        PreprocessConfig(rotation_bins=0)
