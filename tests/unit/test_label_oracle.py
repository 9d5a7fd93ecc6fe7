"""The label oracle (eval.oracle): privileged scene state, Algorithm 1 on the true scene, cache."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.eval import EvaluationError, PlannerInput, SceneState, needs_scene_state
from graspnet2.eval.clutter import ClutterProtocol, draw_objects, run_round, scene_state
from graspnet2.eval.oracle import LabelOraclePlanner, mesh_fingerprint
from graspnet2.geometry import GripperSpec
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.labelling import LabellingConfig
from graspnet2.labelling.scene_grasps import (
    SceneCollisionChecker,
    SceneGraspConfig,
    SceneObject,
    label_scene_grasps,
)
from graspnet2.objects import ObjectMesh
from graspnet2.sim.clutter_world import ClutterWorld, ClutterWorldConfig

CONFIG = LabellingConfig(num_points=60, num_rotations=12)
GRIPPER = GripperSpec()
NO_POINTS = np.zeros((0, 3))


def _on_ground(obj: ObjectMesh, xy=(0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = xy
    T[2, 3] = -obj.mesh.bounds[0, 2]
    return T


@pytest.fixture(scope="module")
def scene() -> tuple[list[ObjectMesh], np.ndarray]:
    """A 60 mm box with a 30 mm neighbour 10 mm beside it: some of the box's labels collide."""
    tall = ObjectMesh("tall", trimesh.creation.box(extents=(0.04, 0.04, 0.06)))
    low = ObjectMesh("low", trimesh.creation.box(extents=(0.04, 0.04, 0.03)))
    poses = np.stack([_on_ground(tall), _on_ground(low, (0.05, 0.0))])
    return [tall, low], poses


@pytest.fixture(scope="module")
def oracle(tmp_path_factory) -> LabelOraclePlanner:
    return LabelOraclePlanner(GRIPPER, CONFIG, cache_dir=tmp_path_factory.mktemp("dbs"))


def _observe(objects, poses, indices=None) -> PlannerInput:
    indices = tuple(range(len(objects))) if indices is None else indices
    return PlannerInput(NO_POINTS, scene_state=SceneState(tuple(objects), poses, indices))


def test_oracle_is_privileged_and_refuses_a_plain_observation(oracle) -> None:
    assert needs_scene_state(oracle)
    assert not needs_scene_state(object())
    with pytest.raises(EvaluationError, match="scene state"):
        oracle(PlannerInput(NO_POINTS))
    assert len(oracle(_observe((), np.zeros((0, 4, 4))))) == 0


def test_oracle_returns_only_collision_free_label_grasps_best_first(oracle, scene) -> None:
    objects, poses = scene
    grasps = oracle(_observe(objects, poses))
    assert isinstance(grasps, GraspSet) and grasps.frame == "scene" and len(grasps) > 0
    assert np.all(np.diff(grasps.score) <= 0)
    assert np.all(grasps.category_prob == 1.0)
    # the same grasps as Algorithm 1 on that scene
    scene_objects = [
        SceneObject(o.name, oracle.database(o), o.mesh, T)
        for o, T in zip(objects, poses, strict=True)
    ]
    labels = label_scene_grasps(scene_objects, GRIPPER, SceneGraspConfig())
    assert len(grasps) == labels.num_pos
    np.testing.assert_allclose(np.sort(grasps.score), np.sort(labels.pos_score))
    # the neighbour blocks some grasps of each object: fewer than the databases hold
    majors = sum(oracle.database(o).num_major for o in objects)
    assert len(grasps) < majors
    # an independent check: none collides with the ground or the other object; each grasp's
    # own object is the one whose surface its grasp point lies on
    checker = SceneCollisionChecker(scene_objects, GRIPPER, SceneGraspConfig())
    for i, (obj, T) in enumerate(zip(objects, poses, strict=True)):
        world = obj.mesh.copy().apply_transform(T)
        _, distance, _ = trimesh.proximity.closest_point(world, grasps.points)
        own = distance < 1e-6
        assert not checker.collides(grasps.poses[own], i).any()


def test_removed_objects_are_excluded(oracle, scene) -> None:
    objects, poses = scene
    both = oracle(_observe(objects, poses))
    alone = oracle(_observe(objects[:1], poses[:1]))
    tall = objects[0].mesh.copy().apply_transform(poses[0])
    _, distance, _ = trimesh.proximity.closest_point(tall, alone.points)
    assert np.all(distance < 1e-6)  # only grasps on the remaining object
    on_tall = np.sum(trimesh.proximity.closest_point(tall, both.points)[1] < 1e-6)
    assert len(alone) > on_tall  # without the neighbour more of its grasps are free


def test_clutter_loop_passes_the_true_scene_only_to_privileged_planners() -> None:
    pool = [
        ObjectMesh("a", trimesh.creation.box(extents=(0.04, 0.03, 0.05))),
        ObjectMesh("b", trimesh.creation.box(extents=(0.035, 0.035, 0.035))),
    ]

    class Recorder:
        name = "recorder"

        def __init__(self, privileged: bool) -> None:
            self.needs_scene_state = privileged
            self.states = []

        def __call__(self, observation: PlannerInput) -> GraspSet:
            self.states.append(observation.scene_state)
            return GraspSet.empty()

    world = ClutterWorldConfig(intrinsics=CameraIntrinsics.from_fov(160, 120))
    protocol = ClutterProtocol("test", 2, "pile", max_attempts=2, rounds=1, seeds=(0,))
    plain, oracle = Recorder(False), Recorder(True)
    run_round(plain, pool, protocol, 0, 0, GRIPPER, world)
    run_round(oracle, pool, protocol, 0, 0, GRIPPER, world)
    assert plain.states == [None, None]
    state = oracle.states[0]
    assert sorted(o.name for o in state.objects) == ["a", "b"] and state.indices == (0, 1)
    assert state.T_scene_obj.shape == (2, 4, 4)
    rng = np.random.default_rng([0, 0])  # the round's: it draws the objects, then builds
    objects = draw_objects(pool, 2, rng)
    with ClutterWorld(objects, GRIPPER, world, rng) as w:
        np.testing.assert_allclose(scene_state(w).T_scene_obj, state.T_scene_obj)
        w.remove(0)
        after = scene_state(w)
        assert after.indices == (1,) and after.objects == (objects[1],)
        np.testing.assert_allclose(after.T_scene_obj[0], w.T_world_obj(1))


def test_databases_are_cached_and_reused(tmp_path, scene) -> None:
    # the caching does not depend on the plan's size: 40 points of 8 rotations (planned twice)
    small = LabellingConfig(num_points=40, num_rotations=8)
    obj = scene[0][0]
    first = LabelOraclePlanner(GRIPPER, small, cache_dir=tmp_path)
    db = first.database(obj)
    assert (first.planned, first.loaded) == (1, 0)
    assert first.database(obj) is db  # memory
    path = first.database_file(obj)
    assert path.is_file() and mesh_fingerprint(obj) in path.name
    assert (path.parent / "config.json").is_file()
    again = LabelOraclePlanner(GRIPPER, small, cache_dir=tmp_path)
    db2 = again.database(obj)
    assert (again.planned, again.loaded) == (0, 1)
    np.testing.assert_array_equal(db2.major_points, db.major_points)
    np.testing.assert_array_equal(db2.supp_score, db.supp_score)
    # another D_min is another directory; a rescaled mesh is another file
    other = LabelOraclePlanner(
        GRIPPER, LabellingConfig(num_points=40, num_rotations=8, d_min_m=0.01), cache_dir=tmp_path
    )
    assert other.cache_dir != first.cache_dir
    scaled = ObjectMesh(obj.name, obj.mesh.copy().apply_scale(0.9))
    assert first.database_file(scaled) != path
    # a corrupt file is re-planned, not fatal
    path.write_bytes(b"not a database")
    third = LabelOraclePlanner(GRIPPER, small, cache_dir=tmp_path)
    np.testing.assert_array_equal(third.database(obj).major_points, db.major_points)
    assert third.planned == 1


def test_a_failed_grasp_point_is_not_offered_again_in_the_round(oracle, scene) -> None:
    objects, poses = scene
    state = SceneState(tuple(objects), poses, (0, 1), episode=(0, 0))
    first = oracle(PlannerInput(NO_POINTS, scene_state=state))
    # same round, both objects still there: the first grasp failed, its point is dropped
    second = oracle(PlannerInput(NO_POINTS, scene_state=state))
    assert len(second) < len(first)
    same_point = np.all(np.isclose(first.points, first.points[0], atol=1e-6), axis=1)
    assert not np.any(np.all(np.isclose(second.points, first.points[0], atol=1e-6), axis=1))
    np.testing.assert_allclose(second.poses, first.poses[~same_point])  # the rest, in order
    # a new round forgets
    fresh = SceneState(tuple(objects), poses, (0, 1), episode=(0, 1))
    np.testing.assert_array_equal(oracle(PlannerInput(NO_POINTS, scene_state=fresh)).poses,
                                  first.poses)  # fmt: skip
    # without an episode (or with skip_failed off) nothing is remembered
    plain = SceneState(tuple(objects), poses, (0, 1))
    for _ in range(2):
        assert len(oracle(PlannerInput(NO_POINTS, scene_state=plain))) == len(first)


def test_deepest_supplementary_first_reorders_within_each_major(oracle, scene) -> None:
    from graspnet2.eval.oracle import deepest_supplementary_first

    db = oracle.database(scene[0][0])
    deep = deepest_supplementary_first(db)
    np.testing.assert_array_equal(deep.supp_offsets, db.supp_offsets)
    for lo, hi in zip(db.supp_offsets[:-1], db.supp_offsets[1:], strict=True):
        assert np.all(np.diff(deep.supp_depth[lo:hi]) <= 0)
        pairs = sorted(zip(db.supp_depth[lo:hi], db.supp_score[lo:hi], strict=True))
        assert sorted(zip(deep.supp_depth[lo:hi], deep.supp_score[lo:hi], strict=True)) == pairs
    with pytest.raises(EvaluationError, match="supplementary_order"):
        LabelOraclePlanner(GRIPPER, CONFIG, supplementary_order="random")
