"""SceneSample validation: every malformed field raises SampleError naming it; casting helpers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from graspnet2.data.errors import SampleError
from graspnet2.data.schema import (
    GRASP_FIELDS,
    LABEL_CATEGORY,
    LABEL_DIM,
    LABEL_NAMES,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_DIM,
    MASK_NAMES,
    MASK_ROTATION,
    PAPER_MASKS,
    PointSource,
    SceneSample,
    empty_grasps,
)
from graspnet2.data.synthetic import random_scene_sample
from graspnet2.exceptions import Graspnet2Error


@pytest.fixture
def sample() -> SceneSample:
    return random_scene_sample(np.random.default_rng(7), scene_id="s00000123", view_index=3)


def _with_row(arr: np.ndarray, row: int, value) -> np.ndarray:
    out = arr.copy()
    out[row] = value
    return out


def test_valid_sample_properties(sample: SceneSample) -> None:
    assert sample.key == "s00000123_03"
    assert sample.num_points == sample.points_world.shape[0] == 2048
    assert sample.num_grasps == 16
    assert sample.object_names == ["sphere_0", "sphere_1", "sphere_2"]
    assert "s00000123_03" in repr(sample) and "2048" in repr(sample)
    assert set(np.unique(sample.point_source)) == {int(s) for s in PointSource}


def test_constants_are_consistent() -> None:
    assert LABEL_DIM == len(LABEL_NAMES) == 8 and MASK_DIM == len(MASK_NAMES) == 4
    assert LABEL_NAMES[LABEL_NORMAL] == ("n_x", "n_y", "n_z")
    assert LABEL_NAMES[LABEL_ROTATION] == ("r_x", "r_y", "r_z")
    assert LABEL_NAMES[LABEL_CATEGORY] == "Q_b" and LABEL_NAMES[LABEL_SCORE] == "score"
    assert [int(s) for s in PointSource] == [0, 1, 2, 3, 4]
    assert PAPER_MASKS[PointSource.GROUND] == (0, 0, 1, 0)
    assert PAPER_MASKS[PointSource.POSITIVE] == (1, 1, 1, 1)
    assert PAPER_MASKS[PointSource.SCENE_NEGATIVE] == PAPER_MASKS[PointSource.OBJECT_NEGATIVE]


def _bad_cases(s: SceneSample) -> dict[str, tuple[dict, str]]:
    n = s.num_points
    pos = int(np.flatnonzero(s.point_source == PointSource.POSITIVE)[0])
    ground = int(np.flatnonzero(s.point_source == PointSource.GROUND)[0])
    obj = int(np.flatnonzero(s.point_source == PointSource.OBSERVED)[0])
    labels_rot_not_orth = s.labels.copy()
    labels_rot_not_orth[pos, LABEL_ROTATION] = labels_rot_not_orth[pos, LABEL_NORMAL]
    masks_rot_only = s.masks.copy()
    masks_rot_only[obj, MASK_ROTATION] = 1.0
    labels_rot_only = s.labels.copy()
    labels_rot_only[obj, LABEL_ROTATION] = [1.0, 0.0, 0.0]
    meta_no_names = {k: v for k, v in s.meta.items() if k != "object_names"}
    grasps_missing = {k: v for k, v in s.grasps.items() if k != "width"}
    return {
        "points dtype": ({"points_world": s.points_world.astype(np.float64)}, "from_arrays"),
        "points shape": ({"points_world": s.points_world[:, :2].copy()}, "(N, 3)"),
        "points nan": ({"points_world": _with_row(s.points_world, 5, np.nan)}, "NaN"),
        "points inf": ({"points_world": _with_row(s.points_world, 5, np.inf)}, "infinite"),
        "labels shape": ({"labels": s.labels[:, :7].copy()}, "labels must have shape"),
        "labels rows": ({"labels": s.labels[:-1].copy()}, f"({n}, 8)"),
        "masks half": ({"masks": _with_row(s.masks, 0, 0.5)}, "masks must be 0 or 1"),
        "masks dtype": ({"masks": s.masks.astype(np.float16)}, "masks must have dtype float32"),
        "q_b half": ({"labels": _set(s.labels, pos, LABEL_CATEGORY, 0.5)}, "Q_b"),
        "score above 1": ({"labels": _set(s.labels, pos, LABEL_SCORE, 1.5)}, "[0, 1]"),
        "normal not unit": ({"labels": _set(s.labels, pos, 0, 3.0)}, "normal labels must be unit"),
        "rotation not orthogonal": ({"labels": labels_rot_not_orth}, "orthogonal"),
        "rotation without normal": (
            {"masks": masks_rot_only, "labels": labels_rot_only},
            "m_rotation = 1 must also have m_normal = 1",
        ),
        "source value": ({"point_source": _with_row(s.point_source, obj, 7)}, "point_source"),
        "source dtype": ({"point_source": s.point_source.astype(np.int64)}, "int8"),
        "ground segment": ({"segment_id": _with_row(s.segment_id, ground, 0)}, "ground"),
        "object segment -1": ({"segment_id": _with_row(s.segment_id, obj, -1)}, "ground"),
        "segment range": ({"segment_id": _with_row(s.segment_id, obj, 3)}, "-1..2"),
        "split": ({"split": "training"}, "split must be one of"),
        "scene id dot": ({"scene_id": "s0.1"}, "scene_id"),
        "scene id empty": ({"scene_id": ""}, "scene_id"),
        "scene id long": ({"scene_id": "s" * 65}, "scene_id"),
        "view negative": ({"view_index": -1}, "view_index"),
        "view bool": ({"view_index": True}, "view_index"),
        "seed float": ({"seed": 1.5}, "seed"),
        "meta missing": ({"meta": meta_no_names}, "object_names"),
        "meta not json": ({"meta": {**s.meta, "extra": np.zeros(3)}}, "JSON"),
        "meta nan": ({"meta": {**s.meta, "extra": float("nan")}}, "JSON"),
        "meta poses": (
            {"meta": {**s.meta, "T_world_obj": s.meta["T_world_obj"][:2]}},
            "T_world_obj",
        ),
        "meta cam": ({"meta": {**s.meta, "T_world_cam": [[1, 0, 0], [0, 1, 0]]}}, "T_world_cam"),
        "meta intrinsics": (
            {"meta": {**s.meta, "intrinsics": {"width": 640, "height": 480}}},
            "intrinsics",
        ),
        "meta fx": (
            {"meta": {**s.meta, "intrinsics": {**s.meta["intrinsics"], "fx": 0.0}}},
            "fx",
        ),
        "grasps missing": ({"grasps": grasps_missing}, "grasps lacks ['width']"),
        "grasps dtype": (
            {"grasps": {**s.grasps, "depth": s.grasps["depth"].astype(np.float64)}},
            "grasps['depth'] must have dtype float32",
        ),
        "grasps length": (
            {"grasps": {**s.grasps, "score": s.grasps["score"][:-1]}},
            "grasps['score'] must have shape",
        ),
        "grasps object": (
            {"grasps": {**s.grasps, "object_index": np.full(16, 5, np.int32)}},
            "object_index",
        ),
        "grasps approach": (
            {"grasps": {**s.grasps, "approach": 2 * s.grasps["approach"]}},
            "unit vectors",
        ),
        "grasps extra": (
            {"grasps": {**s.grasps, "supp_rank": np.zeros(3, np.int32)}},
            "first dimension G = 16",
        ),
        "grasps nan": (
            {"grasps": {**s.grasps, "width": _with_row(s.grasps["width"], 0, np.nan)}},
            "NaN",
        ),
    }


def _set(arr: np.ndarray, row: int, col: int, value: float) -> np.ndarray:
    out = arr.copy()
    out[row, col] = value
    return out


CASES = sorted(_bad_cases(random_scene_sample(np.random.default_rng(7))))


@pytest.mark.parametrize("case", CASES)
def test_invalid_field_raises(sample: SceneSample, case: str) -> None:
    changes, fragment = _bad_cases(sample)[case]
    with pytest.raises(SampleError) as info:
        dataclasses.replace(sample, **changes)
    message = str(info.value)
    assert fragment in message, message
    assert message.startswith("scene sample ")
    assert isinstance(info.value, Graspnet2Error) and isinstance(info.value, ValueError)


def test_empty_cloud_is_rejected(sample: SceneSample) -> None:
    empty = {
        "points_world": np.zeros((0, 3), np.float32),
        "labels": np.zeros((0, 8), np.float32),
        "masks": np.zeros((0, 4), np.float32),
        "point_source": np.zeros(0, np.int8),
        "segment_id": np.zeros(0, np.int16),
    }
    with pytest.raises(SampleError, match="empty"):
        dataclasses.replace(sample, **empty)


def test_from_arrays_casts_and_canonicalises(sample: SceneSample) -> None:
    meta = dict(sample.meta)
    meta["T_world_cam"] = np.asarray(meta["T_world_cam"])  # arrays and tuples become lists
    meta["tote_size_m"] = (np.float64(0.2), 0.2)
    rebuilt = SceneSample.from_arrays(
        scene_id=sample.scene_id,
        view_index=np.int64(sample.view_index),
        seed=sample.seed,
        split=sample.split,
        points_world=sample.points_world.astype(np.float64),
        labels=sample.labels.astype(np.float64),
        masks=sample.masks.astype(np.int64),
        point_source=sample.point_source.astype(np.int64),
        segment_id=sample.segment_id.astype(np.float64),
        meta=meta,
        grasps={k: v.astype(np.float64) for k, v in sample.grasps.items()},
    )
    assert rebuilt.points_world.dtype == np.float32 and rebuilt.point_source.dtype == np.int8
    assert rebuilt.grasps["object_index"].dtype == np.int32
    assert rebuilt.meta["tote_size_m"] == [0.2, 0.2]
    assert type(rebuilt.view_index) is int
    assert rebuilt == dataclasses.replace(sample, meta=rebuilt.meta)


def test_from_arrays_refuses_lossy_integers(sample: SceneSample) -> None:
    fields = {f.name: getattr(sample, f.name) for f in dataclasses.fields(sample)}
    with pytest.raises(SampleError, match="int16 range"):
        SceneSample.from_arrays(
            **{**fields, "segment_id": sample.segment_id.astype(np.int64) + 40000}
        )
    with pytest.raises(SampleError, match="non-integer"):
        SceneSample.from_arrays(**{**fields, "point_source": sample.point_source + 0.5})


def test_grasps_default_and_empty(sample: SceneSample) -> None:
    fields = {f.name: getattr(sample, f.name) for f in dataclasses.fields(sample)}
    without = SceneSample.from_arrays(**{**fields, "grasps": None})
    assert without.num_grasps == 0
    assert set(without.grasps) == set(GRASP_FIELDS)
    assert all(v.shape[0] == 0 for v in empty_grasps().values())


def test_meta_tuples_are_stored_as_lists(sample: SceneSample) -> None:
    s = dataclasses.replace(sample, meta={**sample.meta, "drop_order": (2, 0, 1)})
    assert s.meta["drop_order"] == [2, 0, 1]


def test_equality_is_exact(sample: SceneSample) -> None:
    same = dataclasses.replace(sample, points_world=sample.points_world.copy())
    assert same == sample
    moved = sample.points_world.copy()
    moved[0, 0] += 1e-6
    assert dataclasses.replace(sample, points_world=moved) != sample
    assert dataclasses.replace(sample, meta={**sample.meta, "x": 1}) != sample
    assert dataclasses.replace(sample, grasps={**sample.grasps, "extra": np.zeros(16)}) != sample
    with pytest.raises(TypeError):
        hash(sample)


def test_samples_are_frozen(sample: SceneSample) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        sample.split = "test"  # type: ignore[misc]


def _with_rotation_sets(s: SceneSample, seed: int = 0) -> SceneSample:
    """``s`` with random rotation sets on its rotation-supervised points (bit 0 always)."""
    rng = np.random.default_rng(seed)
    supervised = s.masks[:, 1] > 0.5
    bits = rng.integers(0, 2**36, size=s.num_points, dtype=np.uint64) | np.uint64(1)
    mask = np.where(supervised, bits, np.uint64(0)).astype(np.uint64)
    return dataclasses.replace(s, rotation_mask=mask, meta={**s.meta, "num_rotations": 36})


def test_rotation_sets_are_validated(sample: SceneSample) -> None:
    with_sets = _with_rotation_sets(sample)
    assert with_sets.rotation_mask is not None and with_sets != sample
    rows = np.flatnonzero(sample.masks[:, 1] > 0.5)
    free = np.flatnonzero(sample.masks[:, 1] < 0.5)
    assert len(rows) and len(free)
    bad = {
        "bit 0": _with_row(with_sets.rotation_mask, rows[0], np.uint64(2)),
        "not supervised": _with_row(with_sets.rotation_mask, free[0], np.uint64(1)),
        "beyond num_rotations": _with_row(with_sets.rotation_mask, rows[0], np.uint64(2**40 + 1)),
    }
    for match, mask in bad.items():
        with pytest.raises(SampleError, match=match):
            dataclasses.replace(with_sets, rotation_mask=mask)
    with pytest.raises(SampleError, match="num_rotations"):
        dataclasses.replace(with_sets, meta=sample.meta)
    with pytest.raises(SampleError, match="dtype uint64"):
        dataclasses.replace(with_sets, rotation_mask=with_sets.rotation_mask.astype(np.int64))


def test_rotation_sets_survive_a_shard_and_old_shards_have_none(sample, tmp_path) -> None:
    from graspnet2.data.shards import decode_sample, encode_sample

    with_sets = _with_rotation_sets(sample)
    for s in (with_sets, sample):
        members = dict(encode_sample(s))
        assert ("rotations.npy" in members) == (s.rotation_mask is not None)
        back = decode_sample(s.key, members)
        assert back == s
    assert decode_sample(sample.key, dict(encode_sample(sample))).rotation_mask is None
