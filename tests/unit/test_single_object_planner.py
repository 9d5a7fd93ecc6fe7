"""Single-object planning (paper IV.A) on analytic boxes, and the grasp database file format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.exceptions import GraspDatabaseError
from graspnet2.geometry import GripperSpec
from graspnet2.labelling import GraspDatabase, LabellingConfig, database_path, plan_object
from graspnet2.labelling.config import supplementary_steps
from graspnet2.labelling.contacts import close_jaws
from graspnet2.objects import ObjectMesh
from graspnet2.quality import GraspQualityConfig, score_grasps

FAST = LabellingConfig(num_points=60, num_rotations=12)


@pytest.fixture(scope="module")
def slab() -> ObjectMesh:
    """100 x 100 x 30 mm: only its 30 mm thickness fits the 60 mm paper gripper."""
    return ObjectMesh("slab", trimesh.creation.box(extents=(0.1, 0.1, 0.03)))


@pytest.fixture(scope="module")
def slab_db(slab: ObjectMesh) -> GraspDatabase:
    return plan_object(slab, GripperSpec(), FAST, np.random.default_rng(0))


def test_wide_faces_are_negative_and_edges_give_grasps(slab_db: GraspDatabase) -> None:
    db = slab_db
    assert db.num_major > 0 and db.num_negative > 0
    assert db.num_major + db.num_negative == FAST.num_points
    # grasps on the broad faces (|n_z| = 1) are impossible: the slab is wider than the opening
    assert np.all(np.abs(db.major_approach[:, 2]) < 0.5)
    broad = np.abs(db.neg_normals[:, 2]) > 0.99
    assert broad.sum() >= 0.5 * db.num_negative
    # side grasps close across the 30 mm thickness: opening along z, width 30 mm
    assert np.all(np.abs(db.major_opening[:, 2]) > 0.9)
    assert np.allclose(db.major_width, 0.03, atol=1e-6)


def test_major_grasps_are_force_closure_and_deep_enough(slab_db: GraspDatabase) -> None:
    db = slab_db
    assert np.all(db.major_q_c > 0)
    assert np.all(db.major_depth > FAST.d_min_m)
    assert np.all((db.major_score >= 0) & (db.major_score <= 1))
    assert np.allclose(np.sum(db.major_approach * db.major_opening, axis=1), 0, atol=1e-9)


def test_supplementary_grasps_are_sorted_and_within_depth_range(slab_db: GraspDatabase) -> None:
    db = slab_db
    assert db.supp_offsets[-1] > 0
    for g in range(db.num_major):
        lo, hi = db.supp_offsets[g], db.supp_offsets[g + 1]
        scores = db.supp_score[lo:hi]
        assert np.all(np.diff(scores) <= 1e-12)
        assert np.all(db.supp_q_c[lo:hi] > 0)
        depths = db.supp_depth[lo:hi]
        assert np.all(depths >= FAST.d_min_m - 1e-12) and np.all(depths < db.major_depth[g])
        # on a 1 mm grid from D_min
        steps = (depths - FAST.d_min_m) / FAST.supplementary_step_m
        assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_major_quality_is_reproducible_from_its_grasp(
    slab: ObjectMesh, slab_db: GraspDatabase
) -> None:
    """Re-closing a stored major grasp gives the stored width and Q_c (nothing lost in storage)."""
    db = slab_db
    grasps = db.major_grasps()[:5]
    contacts = close_jaws(slab.mesh, grasps, GripperSpec(), FAST.contacts)
    assert np.all(contacts.valid)
    quality = score_grasps(
        contacts.points,
        contacts.normals,
        slab.center_of_mass,
        db.meta["torque_scale"],
        FAST.quality,
        db.meta["q_ref"],
    )
    assert np.allclose(quality.q_c, db.major_q_c[:5])
    assert np.allclose(contacts.width, db.major_width[:5])


def test_cube_grasps_follow_the_geometry() -> None:
    """40 mm cube, 60 mm opening, 8 mm fingers: a face point admits a grasp iff the open
    fingers clear the cube along some axis, i.e. its offset from the face centre along the
    other axis is below (60 - 40) / 2 = 10 mm minus the sweep margins. Grasps whose closing
    line passes nearer the centre of mass score higher."""
    cube = ObjectMesh("cube", trimesh.creation.box(extents=(0.04, 0.04, 0.04)))
    config = LabellingConfig(num_points=80, num_rotations=12)
    db = plan_object(cube, GripperSpec(), config, np.random.default_rng(1))

    def in_face_offset(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        tangential = np.abs(points) * (1 - np.abs(normals))  # zero the normal axis
        tangential[np.abs(normals) > 0.5] = np.inf
        return tangential.min(axis=1)  # the smaller of the two in-face offsets

    assert np.all(in_face_offset(db.major_points, db.major_approach) < 0.0085)
    assert np.all(in_face_offset(db.neg_points, db.neg_normals) > 0.006)
    offset = np.linalg.norm(
        np.cross(db.major_points - cube.center_of_mass, db.major_opening), axis=1
    )
    near = db.major_score[offset < np.median(offset)].mean()
    far = db.major_score[offset >= np.median(offset)].mean()
    assert near > far


def test_planning_is_deterministic(slab: ObjectMesh, slab_db: GraspDatabase) -> None:
    again = plan_object(slab, GripperSpec(), FAST, np.random.default_rng(0))
    assert np.array_equal(again.major_points, slab_db.major_points)
    assert np.array_equal(again.supp_q_c, slab_db.supp_q_c)


def test_database_round_trip_and_atomic_write(tmp_path: Path, slab_db: GraspDatabase) -> None:
    path = slab_db.save(database_path(tmp_path, "slab"))
    assert path.name == "slab.grasps.npz"
    assert [p.name for p in tmp_path.iterdir()] == ["slab.grasps.npz"]  # no temporary leftovers
    loaded = GraspDatabase.load(path)
    assert loaded.meta["version"] == 2 and loaded.meta["labelling"]["num_points"] == 60
    for key in ("major_points", "major_q_c", "supp_offsets", "supp_score", "neg_normals"):
        assert np.array_equal(getattr(loaded, key), getattr(slab_db, key))
    grasps, q_c = loaded.supplementary(0)
    assert len(grasps) == len(q_c) == loaded.supp_offsets[1]


def test_corrupt_database_is_reported_by_name(tmp_path: Path, slab_db: GraspDatabase) -> None:
    path = slab_db.save(tmp_path / "slab.grasps.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(GraspDatabaseError, match="slab.grasps.npz"):
        GraspDatabase.load(path)
    with pytest.raises(GraspDatabaseError, match="does not exist"):
        GraspDatabase.load(tmp_path / "missing.grasps.npz")


def test_planner_config_validation() -> None:
    with pytest.raises(ValueError, match="d_min_m"):
        LabellingConfig(d_min_m=20.0)
    with pytest.raises(ValueError, match="negative_rule"):
        LabellingConfig(negative_rule="sometimes")


def _smooth_blob() -> ObjectMesh:
    """A 36 x 44 x 52 mm ellipsoid: curved everywhere, so most rotations fit and close."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    mesh.apply_scale((0.018, 0.022, 0.026))
    return ObjectMesh("blob", mesh)


@pytest.mark.parametrize("rule", ["no_force_closure", "no_valid_rotation"])
@pytest.mark.parametrize(
    "make",
    [_smooth_blob, lambda: ObjectMesh("slab", trimesh.creation.box(extents=(0.1, 0.1, 0.03)))],
)
def test_staged_quality_search_equals_the_full_search(rule, make) -> None:
    """The staged search skips soft-finger hulls but must give the same database, bit for bit.
    40 points of 12 rotations each (480 candidates; the time is one hull per evaluation)."""
    obj = make()
    config = LabellingConfig(num_points=40, num_rotations=12, negative_rule=rule)
    staged = plan_object(obj, GripperSpec(), config, np.random.default_rng(3))
    full = plan_object(obj, GripperSpec(), config, np.random.default_rng(3), search="all")
    assert staged.num_major > 10 and staged.supp_offsets[-1] > 0
    for name in GraspDatabase.__dataclass_fields__:
        a, b = getattr(staged, name), getattr(full, name)
        if isinstance(a, np.ndarray):  # the rotation sets are NaN where a rotation fails
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    t_staged, t_full = staged.meta["timings_s"], full.meta["timings_s"]
    assert staged.meta["counts"] == full.meta["counts"]
    # the point of it: fewer soft-finger hulls for the same answer
    assert t_staged["num_soft_hulls"] < t_full["num_soft_hulls"]


def _assert_same_database(staged: GraspDatabase, full: GraspDatabase) -> None:
    for name in GraspDatabase.__dataclass_fields__:
        a, b = getattr(staged, name), getattr(full, name)
        if isinstance(a, np.ndarray):  # the rotation sets are NaN where a rotation fails
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    assert staged.meta["counts"] == full.meta["counts"]


@pytest.mark.parametrize("rule", ["no_force_closure", "no_valid_rotation"])
@pytest.mark.parametrize("case", ["ties", "eliminations"])
def test_staged_search_handles_ties_and_eliminations(rule, case, monkeypatch) -> None:
    """The cases the staged search can get wrong, forced: every major's score clipped to 1.0
    (a reference quality 50x too small: the winner is decided by Q_c among tied rotations), and
    no soft-finger closure at all (soft_finger_radius 0: every evaluated group is eliminated
    and the next best tried, round after round, until no rotation is left)."""
    import graspnet2.labelling.scoring as scoring_module
    import graspnet2.labelling.single_object as planner_module

    quality = GraspQualityConfig(soft_finger_radius=0.0 if case == "eliminations" else 0.005)
    if case == "ties":
        real = planner_module.reference_quality
        monkeypatch.setattr(planner_module, "reference_quality", lambda *a: real(*a) / 50)
    config = LabellingConfig(num_points=40, num_rotations=12, negative_rule=rule, quality=quality)
    rounds: list[int] = []
    soft = scoring_module.Scoring.soft

    def counting(self, contacts, rows, timings):
        rounds.append(len(rows))
        return soft(self, contacts, rows, timings)

    monkeypatch.setattr(scoring_module.Scoring, "soft", counting)
    staged = plan_object(_smooth_blob(), GripperSpec(), config, np.random.default_rng(3))
    staged_rounds = list(rounds)
    monkeypatch.setattr(scoring_module.Scoring, "soft", soft)
    full = plan_object(
        _smooth_blob(), GripperSpec(), config, np.random.default_rng(3), search="all"
    )
    _assert_same_database(staged, full)
    if case == "ties":
        assert staged.num_major > 10 and np.all(staged.major_score == 1.0)
        # the first round took every tied rotation of each point, more than one per point
        assert staged_rounds[0] > 40
    else:
        assert len(staged_rounds) > 3  # eliminated groups, then the next best, again and again
        assert staged.num_major == (40 - staged.num_negative)


def test_staged_search_falls_back_to_the_full_one_where_the_score_needs_q_fc() -> None:
    obj = _smooth_blob()
    raw = LabellingConfig(
        num_points=40, num_rotations=8, quality=GraspQualityConfig(score_mode="raw")
    )
    staged = plan_object(obj, GripperSpec(), raw, np.random.default_rng(0))
    full = plan_object(obj, GripperSpec(), raw, np.random.default_rng(0), search="all")
    assert np.array_equal(staged.major_score, full.major_score)
    assert staged.meta["timings_s"]["num_soft_hulls"] == full.meta["timings_s"]["num_soft_hulls"]


def test_supplementary_steps_spread_evenly_and_keep_both_ends() -> None:
    steps = np.array([3, 17, 0, 8, 9])
    owner, local = supplementary_steps(steps, 8)
    assert np.array_equal(np.bincount(owner, minlength=5), [3, 8, 0, 8, 8])
    for g, n in enumerate(steps):
        mine = local[owner == g]
        if n == 0:
            continue
        assert mine[0] == 0 and mine[-1] == n - 1  # D_min and the deepest step
        assert np.all(np.diff(mine) >= 1)  # distinct, increasing
        if n > 8:  # spread: no gap more than one step wider than another
            gaps = np.diff(mine)
            assert gaps.max() - gaps.min() <= 1
    # None: every step
    owner_all, local_all = supplementary_steps(steps, None)
    assert len(owner_all) == steps.sum()
    assert np.array_equal(local_all[owner_all == 1], np.arange(17))


def test_max_supplementary_bounds_fall_backs_to_a_subset_of_the_full_grid() -> None:
    obj = _smooth_blob()
    base = dict(num_points=60, num_rotations=12, d_min_m=0.010, supplementary_step_m=0.002)
    full = plan_object(obj, GripperSpec(), LabellingConfig(**base), np.random.default_rng(1))
    capped = plan_object(
        obj, GripperSpec(), LabellingConfig(**base, max_supplementary=3), np.random.default_rng(1)
    )
    # the majors do not depend on the fall-backs
    assert np.array_equal(full.major_points, capped.major_points)
    per_full, per_capped = np.diff(full.supp_offsets), np.diff(capped.supp_offsets)
    assert per_capped.max() <= 3 and per_full.max() > 3
    for g in range(capped.num_major):
        a = capped.supp_depth[capped.supp_offsets[g] : capped.supp_offsets[g + 1]]
        b = full.supp_depth[full.supp_offsets[g] : full.supp_offsets[g + 1]]
        assert set(np.round(a, 9)) <= set(np.round(b, 9))
    with pytest.raises(ValueError, match="max_supplementary"):
        LabellingConfig(max_supplementary=1)


def test_fall_back_floor_keeps_majors_and_drops_only_shallower_fall_backs() -> None:
    obj = ObjectMesh("brick", trimesh.creation.box(extents=(0.03, 0.04, 0.05)))
    base = dict(num_points=60, num_rotations=12, d_min_m=0.010, supplementary_step_m=0.002)
    full = plan_object(obj, GripperSpec(), LabellingConfig(**base), np.random.default_rng(1))
    floored = plan_object(
        obj,
        GripperSpec(),
        LabellingConfig(**base, supplementary_min_depth_m=0.016),
        np.random.default_rng(1),
    )
    assert np.array_equal(full.major_depth, floored.major_depth)
    assert full.supp_depth.min() < 0.016 - 1e-9
    assert floored.supp_depth.min() >= 0.016 - 1e-9
    # exactly the full plan's fall-backs at or below the floor's depth, per major
    for g in range(full.num_major):
        a = full.supp_depth[full.supp_offsets[g] : full.supp_offsets[g + 1]]
        b = floored.supp_depth[floored.supp_offsets[g] : floored.supp_offsets[g + 1]]
        assert sorted(np.round(a[a >= 0.016 - 1e-9], 9)) == sorted(np.round(b, 9))
    with pytest.raises(ValueError, match="supplementary_min_depth_m"):
        LabellingConfig(d_min_m=0.02, supplementary_min_depth_m=0.01)
