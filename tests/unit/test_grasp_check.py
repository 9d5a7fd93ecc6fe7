"""Analytic grasp checking for RAHP: collision, the object between the fingers, Q_c > 0."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from graspnet2.data.schema import SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.judges.analytic import (
    CheckScene,
    GraspCheckConfig,
    GraspChecker,
    Outcome,
    check_grasps,
)
from graspnet2.eval.judges.scenes import LabellingSetup, SceneBuilder, labelling_from_dataset
from graspnet2.geometry import GraspBatch, GripperSpec
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.labelling import LabellingConfig, plan_object
from graspnet2.labelling.database import database_path
from graspnet2.labelling.point_labels import label_view
from graspnet2.labelling.scene_grasps import SceneGraspConfig, SceneObject, label_scene_grasps
from graspnet2.objects import ObjectMesh
from tests.import_probe import packages_loaded_by, probe_group

GRIPPER = GripperSpec()
BOX = (0.04, 0.04, 0.06)  # 40 mm across: inside the 60 mm opening


def _on_ground(obj: ObjectMesh, xy=(0.0, 0.0), z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = xy
    T[2, 3] = z - obj.mesh.bounds[0, 2]
    return T


def _box(name: str, extents=BOX) -> ObjectMesh:
    return ObjectMesh(name, trimesh.creation.box(extents=extents))


def _top_grasp(x=0.0, y=0.0, top=0.06, depth=0.02, opening=(1.0, 0.0, 0.0)) -> GraspSet:
    """A grasp from above with the jaws closing along ``opening``."""
    return GraspSet.create(
        points=[[x, y, top]],
        approach=[[0.0, 0.0, 1.0]],
        opening=[opening],
        depth=depth,
        width=GRIPPER.max_opening_m,
        score=[1.0],
    )


@pytest.fixture(scope="module")
def box_scene() -> CheckScene:
    box = _box("box")
    return CheckScene((box,), _on_ground(box)[None], "one_box")


def test_antipodal_top_grasp_is_positive(box_scene) -> None:
    check = check_grasps(box_scene, _top_grasp(), GRIPPER)
    assert check.outcome.tolist() == [Outcome.POSITIVE]
    assert check.positive.tolist() == [True]
    assert not check.collides[0]
    assert check.object_index[0] == 0
    assert check.q_c[0] > 0
    assert 0 < check.score[0] <= 1
    assert check.width[0] == pytest.approx(0.04, abs=1e-3)


def test_the_same_grasp_moved_into_the_ground_collides(box_scene) -> None:
    # fingertips 10 mm below the ground
    check = check_grasps(box_scene, _top_grasp(depth=0.07), GRIPPER)
    assert check.collides[0]
    assert check.outcome[0] == Outcome.COLLISION
    assert not check.positive[0]
    assert check.object_index[0] == -1


def test_a_grasp_in_free_air_grasps_nothing(box_scene) -> None:
    check = check_grasps(box_scene, _top_grasp(x=0.3), GRIPPER)
    assert check.outcome[0] == Outcome.NO_OBJECT
    assert not check.collides[0] and not check.positive[0]
    assert check.q_c[0] == 0.0


def test_a_finger_inside_the_object_collides(box_scene) -> None:
    # shifted 20 mm sideways: the +x finger (x in [10, 18] mm beyond the centre) is in the box
    check = check_grasps(box_scene, _top_grasp(x=0.02), GRIPPER)
    assert check.outcome[0] == Outcome.COLLISION


def test_a_grasp_without_force_closure_is_negative() -> None:
    """A wedge: the pads touch faces 40 degrees apart, outside mu = 0.2 friction cones."""
    half = np.tan(np.radians(20.0))
    verts = np.array(
        [
            [-0.005 - 0.04 * half, -0.02, 0.0],
            [0.005 + 0.04 * half, -0.02, 0.0],
            [0.005, -0.02, 0.04],
            [-0.005, -0.02, 0.04],
        ]
    )
    poly = np.vstack([verts, verts + [0.0, 0.04, 0.0]])
    mesh = trimesh.convex.convex_hull(poly)
    obj = ObjectMesh("wedge", mesh)
    scene = CheckScene((obj,), np.eye(4)[None])
    check = check_grasps(scene, _top_grasp(top=0.04, depth=0.02), GRIPPER)
    assert check.object_index[0] == 0
    assert check.outcome[0] == Outcome.NO_FORCE_CLOSURE
    assert check.q_c[0] == 0.0 and not check.positive[0]


def test_approach_volume_blocks_like_the_labels() -> None:
    """An object floating 40 mm above the gripper's palm: the open gripper is free, the approach
    volume (0.10 m, the labelling default) is not."""
    box, lid = _box("box"), _box("lid", (0.1, 0.1, 0.01))
    top = 0.06 + 0.045 - 0.02 + GRIPPER.palm_thickness_m + 0.04  # palm top + 40 mm
    scene = CheckScene((box, lid), np.stack([_on_ground(box), _on_ground(lid, z=top)]))
    assert check_grasps(scene, _top_grasp(), GRIPPER).outcome[0] == Outcome.COLLISION
    no_volume = GraspCheckConfig(collision=SceneGraspConfig(approach_clearance_m=0.0))
    assert check_grasps(scene, _top_grasp(), GRIPPER, no_volume).outcome[0] == Outcome.POSITIVE


def test_two_objects_between_the_fingers() -> None:
    """Two 10 mm slabs side by side along the closing axis: each pad first touches another."""
    a, b = _box("a", (0.01, 0.04, 0.06)), _box("b", (0.01, 0.04, 0.06))
    scene = CheckScene((a, b), np.stack([_on_ground(a, (-0.012, 0)), _on_ground(b, (0.012, 0))]))
    # physical rule: the jaws squeeze both slabs
    first_touch = GraspCheckConfig(closing="first_touch")
    check = check_grasps(scene, _top_grasp(x=0.002), GRIPPER, first_touch)
    assert check.outcome[0] == Outcome.TWO_OBJECTS and not check.positive[0]
    assert check.object_index[0] == -1
    # the labels' rule: each slab alone, the grasp is on the one nearest its grasp point
    for x, nearest in ((0.002, 1), (-0.002, 0)):
        check = check_grasps(scene, _top_grasp(x=x), GRIPPER)
        assert check.outcome[0] == Outcome.POSITIVE and check.object_index[0] == nearest
    # bare poses carry no grasp point: still one of the slabs
    assert check_grasps(scene, _top_grasp(x=0.002).poses, GRIPPER).positive[0]
    # closing along y over slab b alone: only b lies between the pads, under both rules
    for config in (None, first_touch):
        only_b = check_grasps(scene, _top_grasp(x=0.012, opening=(0.0, 1.0, 0.0)), GRIPPER, config)
        assert only_b.outcome[0] == Outcome.POSITIVE and only_b.object_index[0] == 1


def test_pose_inputs_agree(box_scene) -> None:
    grasps = GraspSet.create(
        points=[[0, 0, 0.06], [0.3, 0, 0.06], [0, 0, 0.06]],
        approach=[[0, 0, 1]] * 3,
        opening=[[1, 0, 0], [1, 0, 0], [0, 1, 0]],
        depth=[0.02, 0.02, 0.07],
        width=0.06,
        score=[0.9, 0.8, 0.7],
    )
    checker = GraspChecker(box_scene, GRIPPER)
    a = checker.check(grasps)
    b = checker.check(grasps.poses)
    c = checker.check(GraspBatch(grasps.points, grasps.approach, grasps.opening, grasps.depth))
    for other in (b, c):
        np.testing.assert_array_equal(a.outcome, other.outcome)
        np.testing.assert_allclose(a.q_c, other.q_c)
    assert a.counts() == {
        "positive": 1,
        "collision": 1,
        "no_object": 1,
        "two_objects": 0,
        "no_force_closure": 0,
    }
    assert len(checker.check(GraspSet.empty())) == 0
    with pytest.raises(EvaluationError, match="shape"):
        checker.check(np.zeros((3, 3, 3)))


@pytest.fixture(scope="module")
def labelled_scene():
    """Two planned boxes resting side by side, labelled by Algorithm 1 steps 4-15."""
    cfg = LabellingConfig(num_points=60, num_rotations=8)
    a, b = _box("a"), _box("b", (0.03, 0.03, 0.03))
    dbs = [plan_object(o, GRIPPER, cfg, np.random.default_rng(i)) for i, o in enumerate((a, b))]
    poses = [_on_ground(a, (0.0, 0.0)), _on_ground(b, (0.045, 0.01))]
    objects = [
        SceneObject(o.name, db, o.mesh, T) for o, db, T in zip((a, b), dbs, poses, strict=True)
    ]
    grasps = label_scene_grasps(objects, GRIPPER, SceneGraspConfig())
    return (a, b), np.stack(poses), dbs, grasps, cfg


def test_label_grasps_pass_their_own_check(labelled_scene) -> None:
    """The check reproduces the labels: every collision-free label grasp is positive, on its
    own object, with the label's Q_c and score."""
    objs, poses, _, grasps, cfg = labelled_scene
    assert grasps.num_pos > 10 and grasps.pos_supplementary.any()
    scene = CheckScene(objs, poses)
    config = GraspCheckConfig.from_labelling(cfg.to_dict(), dataclasses.asdict(SceneGraspConfig()))
    check = check_grasps(scene, grasps.pos_grasps, GRIPPER, config)
    assert check.positive.all(), check.counts()
    np.testing.assert_array_equal(check.object_index, grasps.pos_object)
    np.testing.assert_allclose(check.q_c, grasps.pos_q_c, rtol=1e-6)
    np.testing.assert_allclose(check.score, grasps.pos_score, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(check.width, grasps.pos_width, atol=1e-9)


class _DictObjectSet:
    def __init__(self, objects: dict[str, ObjectMesh]) -> None:
        self.objects = objects
        self.loads = 0

    def names(self) -> list[str]:
        return sorted(self.objects)

    def load(self, name: str) -> ObjectMesh:
        self.loads += 1
        if name not in self.objects:
            raise FileNotFoundError(name)
        return self.objects[name]


def _sample(objs, poses, grasps, view_index: int = 0) -> SceneSample:
    rng = np.random.default_rng(view_index)
    pts, seg = [rng.uniform([-0.1, -0.1, 0], [0.1, 0.1, 0], (300, 3))], [np.full(300, -1)]
    for i, (o, T) in enumerate(zip(objs, poses, strict=True)):
        surf = trimesh.sample.sample_surface(o.mesh, 400, seed=view_index)[0]
        pts.append(surf @ T[:3, :3].T + T[:3, 3])
        seg.append(np.full(400, i))
    cloud = label_view(np.concatenate(pts), np.concatenate(seg), grasps, 0.001)
    g = grasps.pos_grasps
    return SceneSample.from_arrays(
        scene_id="s00000001",
        view_index=view_index,
        seed=0,
        split="test",
        points_world=cloud.points_world,
        labels=cloud.labels,
        masks=cloud.masks,
        point_source=cloud.source,
        segment_id=cloud.segment,
        meta={
            "object_names": [o.name for o in objs],
            "T_world_obj": poses,
            "T_world_cam": np.eye(4),
            "intrinsics": {
                "width": 640,
                "height": 480,
                "fx": 615.0,
                "fy": 615.0,
                "cx": 319.5,
                "cy": 239.5,
            },
        },
        grasps={
            "object_index": grasps.pos_object,
            "points": g.points,
            "approach": g.approach,
            "opening": g.opening,
            "depth": g.depth,
            "width": grasps.pos_width,
            "q_c": grasps.pos_q_c,
            "score": grasps.pos_score,
            "supplementary": grasps.pos_supplementary.astype(np.int8),
        },
    )


def test_scene_builder_from_a_sample(labelled_scene) -> None:
    objs, poses, _, grasps, _ = labelled_scene
    object_set = _DictObjectSet({o.name: o for o in objs})
    builder = SceneBuilder(object_set, GRIPPER)
    s0, s1 = _sample(objs, poses, grasps, 0), _sample(objs, poses, grasps, 1)
    scene = builder.scene(s0)
    assert scene.names == ["a", "b"]
    np.testing.assert_allclose(scene.T_world_obj, poses)
    checker = builder.checker(s0)
    assert builder.checker(s1) is checker  # views of one scene share the checker
    assert object_set.loads == 2  # meshes load once
    g = s0.grasps
    labels = GraspBatch.create(g["points"], g["approach"], g["opening"], g["depth"])
    assert checker.check(labels).positive.all()
    missing = SceneBuilder(_DictObjectSet({}), GRIPPER)
    with pytest.raises(EvaluationError, match="cannot be loaded"):
        missing.scene(s0)


def test_labelling_from_a_dataset_directory(tmp_path, labelled_scene) -> None:
    objs, _, dbs, _, cfg = labelled_scene
    (tmp_path / "meshes").mkdir()
    for o, db in zip(objs, dbs, strict=True):
        o.mesh.export(tmp_path / "meshes" / f"{o.name}.obj")
        db.save(database_path(tmp_path / "objects", o.name))
    settings = {
        "objects": {"kind": "mesh_folder", "root": ".", "limit": None, "scale": 1.0},
        "objects_dir": "objects",
        "gripper": GRIPPER.to_dict(),
        "generator": {
            "grasps": {
                "approach_clearance_m": 0.05,
                "ground_clearance_m": 0.0,
                "use_prefilter": True,
            }
        },
    }
    (tmp_path / "dataset" / "_done").mkdir(parents=True)
    (tmp_path / "dataset" / "_done" / "settings.json").write_text(json.dumps(settings))
    setup = labelling_from_dataset(tmp_path / "dataset", base_dir=tmp_path)
    assert isinstance(setup, LabellingSetup)
    assert setup.object_set.names() == ["a", "b"]
    assert setup.gripper == GRIPPER
    assert setup.config.collision.approach_clearance_m == 0.05
    assert setup.config.quality == cfg.quality and setup.config.contacts == cfg.contacts
    assert isinstance(setup.builder(), SceneBuilder)
    with pytest.raises(EvaluationError, match="settings.json"):
        labelling_from_dataset(tmp_path / "nowhere")


def test_config_validation() -> None:
    with pytest.raises(EvaluationError, match="torque_scale"):
        GraspCheckConfig(torque_scale=-1.0)
    with pytest.raises(EvaluationError, match="closing must be"):
        GraspCheckConfig(closing="both")
    with pytest.raises(EvaluationError, match="closing_margin_m"):
        GraspCheckConfig(closing_margin_m=1.0)
    with pytest.raises(EvaluationError, match="collision"):
        GraspCheckConfig(collision={"approach_clearance_m": 0.1})  # type: ignore[arg-type]
    with pytest.raises(EvaluationError, match="labelling config"):
        GraspCheckConfig.from_labelling({"quality": {}})
    # one pose per object: the objects set M
    with pytest.raises(
        EvaluationError, match=r"T_world_obj must have shape \(M, 4, 4\) with M = 1 "
    ):
        CheckScene((_box("a"),), np.zeros((2, 4, 4)))


@probe_group
def test_eval_never_imports_pybullet() -> None:
    modules = ["graspnet2.eval.judges.analytic", "graspnet2.eval.rahp"]
    loaded = packages_loaded_by(modules, {"pybullet", "pybullet_data", "pybullet_utils"})
    assert not [m for m in loaded if m.startswith("pybullet")]
