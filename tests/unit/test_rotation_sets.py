"""Every valid rotation of a planned point (grasp database version 2, labelling/database.py):
stored as a bitmask with its depth and score, equal under the staged and the full search,
consistent with the major, and read back from version 1 files as the major's rotation alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.database import (
    GraspDatabase,
    rotated_openings,
    rotation_index_of,
)
from graspnet2.labelling.single_object import plan_object
from graspnet2.labelling.sweep import opening_vectors, rotation_angles
from graspnet2.objects import ObjectMesh

# a cylinder: many rotations about a side normal close on its round flanks
CONFIG = LabellingConfig(num_points=60, d_min_m=0.01)


@pytest.fixture(scope="module")
def planned() -> dict[str, GraspDatabase]:
    mesh = trimesh.creation.cylinder(radius=0.02, height=0.08, sections=48)
    obj = ObjectMesh(name="cylinder", mesh=mesh)
    return {
        search: plan_object(obj, GripperSpec(), CONFIG, np.random.default_rng(0), search=search)
        for search in ("staged", "all")
    }


def test_the_staged_search_gives_the_full_searchs_rotation_sets(planned) -> None:
    staged, full = planned["staged"].rotation_sets(), planned["all"].rotation_sets()
    assert np.array_equal(staged.mask, full.mask)
    assert np.array_equal(staged.index, full.index)
    np.testing.assert_allclose(staged.score, full.score, equal_nan=True)


def test_each_set_holds_its_major_and_valid_rotations_only(planned) -> None:
    db = planned["staged"]
    sets = db.rotation_sets()
    valid = sets.valid()
    g = np.arange(db.num_major)
    assert valid[g, sets.index].all()  # the major's own rotation is in its set
    assert sets.counts().max() > 1  # and others are too, on a cylinder
    # a valid rotation has a depth deeper than D_min and a score; the others have neither
    assert np.all(sets.depth[valid] > CONFIG.d_min_m)
    assert np.all(np.isfinite(sets.score[valid])) and np.all(sets.score[valid] > 0)
    assert np.isnan(sets.depth[~valid]).all() and np.isnan(sets.score[~valid]).all()
    assert np.all((sets.mask & ~sets.tested) == 0)  # only checked rotations can pass
    np.testing.assert_allclose(sets.depth[g, sets.index], db.major_depth, atol=1e-6)
    np.testing.assert_allclose(sets.score[g, sets.index], db.major_score, atol=1e-6)
    assert db.meta["counts"]["median_valid_rotations_per_major"] == np.median(sets.counts())


def test_rotation_k_is_the_sweeps_opening_vector(planned) -> None:
    db = planned["staged"]
    sets = db.rotation_sets()
    r = rotated_openings(db.major_approach, db.major_opening, sets.index, sets.num_rotations)
    angles = rotation_angles(sets.num_rotations)
    for g in range(db.num_major):
        sweep = opening_vectors(db.major_approach[g], angles)
        # the same vectors up to sign (r and -r are one grasp)
        dots = np.abs(np.sum(r[g] * sweep, axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-6)
    index = rotation_index_of(db.major_approach, db.major_opening, sets.num_rotations)
    assert np.array_equal(index, sets.index)


def test_version_2_files_round_trip_and_version_1_files_still_read(planned, tmp_path) -> None:
    db = planned["staged"]
    path = db.save(tmp_path / "cylinder.grasps.npz")
    back = GraspDatabase.load(path)
    assert back.meta["version"] == 2
    assert np.array_equal(back.rotation_sets().mask, db.rotation_sets().mask)
    # a version 1 file: no rotation keys
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if not k.startswith("major_rotation_")}
    meta = json.loads(str(arrays.pop("meta")))
    meta["version"] = 1
    old = tmp_path / "old.grasps.npz"
    np.savez(old, meta=np.array(json.dumps(meta)), **arrays)
    v1 = GraspDatabase.load(old)
    sets = v1.rotation_sets()
    assert np.array_equal(sets.index, db.rotation_sets().index)
    assert np.array_equal(sets.counts(), np.ones(db.num_major, dtype=np.int64))
    np.testing.assert_allclose(sets.depth[np.arange(db.num_major), sets.index], db.major_depth)


def test_more_than_64_rotations_are_refused() -> None:
    bitmask = r"num_rotations must be in \[1, 64\] \(a point's valid rotations are a uint64"
    with pytest.raises(ValueError, match=bitmask):
        LabellingConfig(num_rotations=72)
