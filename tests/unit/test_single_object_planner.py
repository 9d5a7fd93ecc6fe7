"""Single-object planning (paper IV.A) on analytic boxes, and the grasp database file format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.exceptions import GraspDatabaseError
from graspnet2.geometry import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.planning import GraspDatabase, PlannerConfig, database_path, plan_object
from graspnet2.planning.contacts import close_jaws
from graspnet2.quality import score_grasps

FAST = PlannerConfig(num_points=60, num_rotations=12)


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
    config = PlannerConfig(num_points=120, num_rotations=12)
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
    assert loaded.meta["version"] == 1 and loaded.meta["planner"]["num_points"] == 60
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
        PlannerConfig(d_min_m=20.0)
    with pytest.raises(ValueError, match="negative_rule"):
        PlannerConfig(negative_rule="sometimes")
