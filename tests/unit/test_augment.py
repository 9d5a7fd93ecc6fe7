"""data/augment.py: quarter turns and mirrors of a view turn its points and labels together, and
the rotation sets name the same physical openings afterwards."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.data.augment import mirrored_sets, turn_matrix, turn_sample
from graspnet2.data.rotation_bins import bin_masks, bin_of
from graspnet2.data.schema import LABEL_NORMAL, LABEL_ROTATION, MASK_ROTATION, SceneSample
from graspnet2.data.transforms import PreprocessConfig, preprocess
from graspnet2.geometry.tangent import angles_about, tangent_frames

N_R = 36


def _sample(rng: np.random.Generator, n: int = 64) -> SceneSample:
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    e1, e2 = tangent_frames(normals)
    phi = rng.uniform(0, 2 * np.pi, n)
    openings = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    labels = np.zeros((n, 8))
    labels[:, LABEL_NORMAL], labels[:, LABEL_ROTATION], labels[:, 6] = normals, openings, 1.0
    masks = np.ones((n, 4))
    sets = rng.integers(0, 2**N_R, size=n, dtype=np.uint64) | np.uint64(1)  # r itself valid
    points = rng.uniform(-0.1, 0.1, size=(n, 3)) * [1, 1, 0.3] + [0, 0, 0.03]
    return SceneSample.from_arrays(
        scene_id="s", view_index=0, seed=0, split="train", points_world=points, labels=labels,
        masks=masks, point_source=np.full(n, 2), segment_id=np.zeros(n),
        meta={"object_names": ["a"], "T_world_obj": [np.eye(4)], "T_world_cam": np.eye(4),
              "intrinsics": {"width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 2, "cy": 2},
              "num_rotations": N_R},
        rotation_mask=sets,
        grasps={"object_index": [0, 0], "points": points[:2], "approach": normals[:2],
                "opening": openings[:2], "depth": [0.01, 0.02], "width": [0.03, 0.03],
                "q_c": [0.5, 0.5], "score": [0.5, 0.5]},
    )  # fmt: skip


def _valid_openings(s: SceneSample) -> list[np.ndarray]:
    """Per point, its valid opening directions (r turned by j pi / N_r about n), (V, 3)."""
    out = []
    for n, r, mask in zip(
        s.labels[:, LABEL_NORMAL], s.labels[:, LABEL_ROTATION], s.rotation_mask, strict=True
    ):
        n, r = n.astype(np.float64), r.astype(np.float64)
        t = np.pi * np.array([j for j in range(N_R) if (int(mask) >> j) & 1]) / N_R
        # Rodrigues about n (r is orthogonal to n)
        out.append(np.cos(t)[:, None] * r + np.sin(t)[:, None] * np.cross(n, r))
    return out


def _same_lines(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two sets of directions are the same up to sign (r and -r are one grasp)."""
    cos = np.abs(a @ b.T)
    return len(a) == len(b) and bool(np.all(cos.max(axis=1) > 1 - 1e-6))


@pytest.mark.parametrize("turns, mirror", [(1, False), (2, False), (3, True), (0, True)])
def test_the_valid_openings_turn_with_the_scene(turns: int, mirror: bool) -> None:
    s = _sample(np.random.default_rng(turns))
    t = turn_sample(s, turns, mirror)
    R = turn_matrix(turns, mirror)
    np.testing.assert_allclose(t.points_world, s.points_world @ R.T, atol=1e-6)
    np.testing.assert_allclose(
        t.labels[:, LABEL_NORMAL], s.labels[:, LABEL_NORMAL] @ R.T, atol=1e-6
    )
    for before, after in zip(_valid_openings(s), _valid_openings(t), strict=True):
        assert _same_lines(before @ R.T, after)


def test_four_turns_and_two_mirrors_are_the_identity() -> None:
    s = _sample(np.random.default_rng(7))
    assert turn_sample(s, 4, False) is s
    back = turn_sample(turn_sample(s, 1, True), 1, True)  # (M R)(M R) = identity
    np.testing.assert_allclose(back.points_world, s.points_world, atol=1e-6)
    np.testing.assert_array_equal(back.rotation_mask, s.rotation_mask)
    assert mirrored_sets(np.array([1 | 2 | 8], np.uint64), N_R)[0] == 1 | (1 << 35) | (1 << 33)


@pytest.mark.parametrize("turns, mirror", [(1, False), (1, True), (2, True)])
def test_the_bin_targets_of_a_turned_view_hold_its_turned_openings(turns, mirror) -> None:
    """The training targets: bin masks computed after the turn (with the mirrored sets) are
    the bins of the stored view's valid openings, turned."""
    s = _sample(np.random.default_rng(3))
    t = turn_sample(s, turns, mirror)
    valid = t.masks[:, MASK_ROTATION] > 0
    got = bin_masks(t.labels[:, LABEL_NORMAL], t.labels[:, LABEL_ROTATION], t.rotation_mask,
                    valid, N_R, 12)  # fmt: skip
    R = turn_matrix(turns, mirror)
    normals = t.labels[:, LABEL_NORMAL].astype(np.float64)
    for i, dirs in enumerate(_valid_openings(s)):
        turned = dirs @ R.T
        n = np.repeat(normals[i][None], len(turned), axis=0)
        want = np.bitwise_or.reduce(np.left_shift(1, bin_of(angles_about(n, turned), 12)))
        assert got[i] == want, i


def test_the_grasp_records_turn_too() -> None:
    s = _sample(np.random.default_rng(4))
    t = turn_sample(s, 3, True)
    R = turn_matrix(3, True)
    assert len(s.grasps["points"]) == 2
    for key in ("points", "approach", "opening"):
        np.testing.assert_allclose(t.grasps[key], s.grasps[key] @ R.T, atol=1e-6)
    np.testing.assert_array_equal(t.grasps["depth"], s.grasps["depth"])


def test_preprocess_turns_training_samples_only() -> None:
    s = _sample(np.random.default_rng(5))
    config = PreprocessConfig(num_points=64, jitter_std_m=0.0, augment_turns=True)
    seen = set()
    for seed in range(16):
        out = preprocess(s, config, np.random.default_rng(seed), train=True)
        world = out.points.astype(np.float64) * out.scale + out.centroid_world
        seen.add(tuple(np.round(np.sort(world[:, 0])[:3], 4)))
    assert len(seen) > 2  # several turns drawn
    plain = preprocess(s, config, np.random.default_rng(0), train=False)
    world = plain.points.astype(np.float64) * plain.scale + plain.centroid_world
    assert np.allclose(np.sort(world[:, 0]), np.sort(s.points_world[:, 0]), atol=1e-6)
