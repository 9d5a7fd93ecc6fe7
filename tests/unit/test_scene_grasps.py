"""Algorithm 1 steps 4-15: scene collision filtering of grasps, supplementary fall-backs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.geometry import GraspBatch, GripperSpec
from graspnet2.labelling import LabellingConfig, plan_object
from graspnet2.labelling.gripper_models import GripperCollisionModel, mesh_collision_object
from graspnet2.labelling.scene_grasps import (
    SceneGraspConfig,
    SceneObject,
    label_scene_grasps,
    swept_gripper_boxes,
)
from graspnet2.objects import ObjectMesh

CONFIG = LabellingConfig(num_points=60, num_rotations=12)


def _on_ground(obj: ObjectMesh, xy=(0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = xy
    T[2, 3] = -obj.mesh.bounds[0, 2]
    return T


@pytest.fixture(scope="module")
def box() -> tuple[ObjectMesh, object]:
    obj = ObjectMesh("box", trimesh.creation.box(extents=(0.04, 0.04, 0.06)))
    return obj, plan_object(obj, GripperSpec(), CONFIG, np.random.default_rng(0))


def test_single_object_on_the_ground(box) -> None:
    obj, db = box
    scene = [SceneObject("box", db, obj.mesh, _on_ground(obj))]
    out = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    assert out.num_pos + len(out.scene_neg_points) == db.num_major
    assert len(out.neg_points) == db.num_negative
    # approaching from below (outward normal pointing down) always hits the ground
    assert np.all(out.pos_grasps.approach[:, 2] > -0.9)
    from_below = np.sum(db.major_approach[:, 2] < -0.9)
    assert from_below > 0 and len(out.scene_neg_points) >= from_below
    # no positive gripper (with its approach volume) reaches below the ground
    boxes = swept_gripper_boxes(GripperSpec(), SceneGraspConfig().approach_clearance_m)
    for T in out.pos_grasps.poses():
        for b in boxes:
            corners = trimesh.bounds.corners(b.bounds_grasp())
            assert np.min((T[:3, :3] @ corners.T).T[:, 2] + T[2, 3]) >= -1e-9


@pytest.fixture(scope="module")
def low_box() -> tuple[ObjectMesh, object]:
    """The 30 mm tall neighbour, planned once for the tests that place it."""
    low = ObjectMesh("low", trimesh.creation.box(extents=(0.04, 0.04, 0.03)))
    return low, plan_object(low, GripperSpec(), CONFIG, np.random.default_rng(1))


def _beside_a_low_neighbour(obj: ObjectMesh, db, low_box) -> tuple[list[SceneObject], ObjectMesh]:
    """``obj`` at the origin and a 30 mm tall box 10 mm beside it (x = 50 mm)."""
    low, low_db = low_box
    scene = [
        SceneObject("a", db, obj.mesh, _on_ground(obj, (0.0, 0.0))),
        SceneObject("b", low_db, low.mesh, _on_ground(low, (0.05, 0.0))),
    ]
    return scene, low


def test_neighbour_blocks_grasps_and_supplementary_grasps_rescue_some(box, low_box) -> None:
    """A 30 mm tall neighbour 10 mm beside the 60 mm box: deep top grasps of the box put a
    finger into it; shallower supplementary grasps (fingertips above 30 mm) clear it."""
    obj, db = box
    scene, low = _beside_a_low_neighbour(obj, db, low_box)
    out = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    alone = label_scene_grasps(scene[:1], GripperSpec(), SceneGraspConfig())
    a_pos = np.sum(out.pos_object == 0)
    assert a_pos < alone.num_pos  # the neighbour blocks some of object a's grasps
    rescued = out.pos_supplementary & (out.pos_object == 0)
    assert np.any(rescued)  # shallower fall-backs fit over the neighbour
    assert np.all(out.pos_grasps.depth[rescued] < 0.06 - 0.03)
    # every positive is collision-free against the other object, checked independently
    model = GripperCollisionModel(GripperSpec())
    others = [mesh_collision_object(s.mesh.copy().apply_transform(s.T_world_obj)) for s in scene]
    for k in range(out.num_pos):
        T = out.pos_grasps[k].poses()[0]
        other = others[1 - out.pos_object[k]]
        assert not model.collides(T, other)


def test_prefilter_matches_plain_fcl(box) -> None:
    obj, db = box
    scene = [
        SceneObject("a", db, obj.mesh, _on_ground(obj, (0.0, 0.0))),
        SceneObject("b", db, obj.mesh, _on_ground(obj, (0.045, 0.02))),
    ]
    fast = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig(use_prefilter=True))
    plain = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig(use_prefilter=False))
    assert np.array_equal(fast.pos_object, plain.pos_object)
    assert np.allclose(fast.pos_grasps.depth, plain.pos_grasps.depth)
    assert np.allclose(fast.scene_neg_points, plain.scene_neg_points)
    assert fast.timings.fcl_calls < plain.timings.fcl_calls


def test_object_on_top_blocks_the_approach(box) -> None:
    """A box resting on top of another blocks top grasps of the lower one via the approach
    volume even where the final gripper pose would be free."""
    obj, db = box
    T_top = _on_ground(obj)
    T_top[2, 3] += 0.06 + 0.03  # 30 mm above the lower box's top face
    scene = [
        SceneObject("low", db, obj.mesh, _on_ground(obj)),
        SceneObject("top", db, obj.mesh, T_top),
    ]
    short = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig(approach_clearance_m=0.0))
    swept = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig(approach_clearance_m=0.1))
    top_down = lambda out: np.sum((out.pos_object == 0) & (out.pos_grasps.approach[:, 2] > 0.9))  # noqa: E731
    assert top_down(swept) == 0
    assert top_down(short) > top_down(swept)
    assert isinstance(swept.pos_grasps, GraspBatch)


def test_margin_keeps_grasps_away_from_neighbours_and_ground(box, low_box) -> None:
    """A margin grows the checked gripper: it can only remove grasps, and the kept ones stay
    that far from the ground."""
    obj, db = box
    low, low_db = low_box
    scene = [
        SceneObject("box", db, obj.mesh, _on_ground(obj)),
        SceneObject("low", low_db, low.mesh, _on_ground(low, (0.045, 0.0))),
    ]
    plain = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    margin = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig(margin_m=0.003))
    assert 0 < margin.num_pos < plain.num_pos
    free = {tuple(np.round(p, 9)) for p in plain.pos_grasps.points}
    assert all(tuple(np.round(p, 9)) in free for p in margin.pos_grasps.points)
    boxes = swept_gripper_boxes(GripperSpec(), SceneGraspConfig().approach_clearance_m)
    for T in margin.pos_grasps.poses():
        for b in boxes:
            corners = trimesh.bounds.corners(b.bounds_grasp())
            assert np.min((T[:3, :3] @ corners.T).T[:, 2] + T[2, 3]) >= 0.003 - 1e-9
    with pytest.raises(ValueError, match="margin_m"):
        SceneGraspConfig(margin_m=-0.001)


def test_deepest_order_takes_the_deepest_free_fall_back(box, low_box) -> None:
    """Same neighbour scene: with supplementary_order="deepest" each rescued grasp is the
    deepest collision-free supplementary of its major, never shallower than Algorithm 1's."""
    import dataclasses

    obj, db = box
    # store each major's fall-backs shallowest first, as if the shallow ones scored best
    bounds = zip(db.supp_offsets[:-1], db.supp_offsets[1:], strict=True)
    order = np.concatenate(
        [lo + np.argsort(db.supp_depth[lo:hi], kind="stable") for lo, hi in bounds]
    )
    fields = ("supp_depth", "supp_width", "supp_q_fc", "supp_q_c", "supp_score")
    db = dataclasses.replace(db, **{f: getattr(db, f)[order] for f in fields})
    scene, low = _beside_a_low_neighbour(obj, db, low_box)
    by_score = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    deepest = label_scene_grasps(
        scene, GripperSpec(), SceneGraspConfig(supplementary_order="deepest")
    )
    # the same majors are rescued (the order does not change whether one is free)
    assert np.array_equal(by_score.pos_supplementary, deepest.pos_supplementary)
    rescued = deepest.pos_supplementary
    assert np.all(deepest.pos_grasps.depth[rescued] >= by_score.pos_grasps.depth[rescued] - 1e-12)
    assert np.any(deepest.pos_grasps.depth[rescued] > by_score.pos_grasps.depth[rescued] + 1e-6)
    # and nothing deeper was free: one step deeper collides with the neighbour (or is no stored
    # supplementary grasp of that major)
    model = GripperCollisionModel(GripperSpec())
    neighbour = mesh_collision_object(low.mesh.copy().apply_transform(scene[1].T_world_obj))
    for k in np.flatnonzero(rescued & (deepest.pos_object == 0)):
        T = deepest.pos_grasps[k].poses()[0]
        assert not model.collides(T, neighbour)
    with pytest.raises(ValueError, match="supplementary_order"):
        SceneGraspConfig(supplementary_order="random")


@pytest.fixture(scope="module")
def cylinder() -> tuple[ObjectMesh, object]:
    """An upright 40 mm cylinder: top grasps keep several rotations of their point."""
    obj = ObjectMesh("cyl", trimesh.creation.cylinder(radius=0.02, height=0.06, sections=48))
    config = LabellingConfig(num_points=60, num_rotations=12, d_min_m=0.01)
    return obj, plan_object(obj, GripperSpec(), config, np.random.default_rng(0))


def test_rotation_sets_are_carried_through_the_scene_check(cylinder, box) -> None:
    """Every positive keeps its rotation set (relative to its own r: bit 0 is itself), and a
    neighbour removes exactly the rotations whose gripper it blocks: the 60 mm box 15 mm
    beside the cylinder (at +y) takes the top grasps that open towards it, not those across."""
    from graspnet2.labelling.database import rotated_openings
    from graspnet2.labelling.scene_grasps import SceneCollisionChecker

    obj, db = cylinder
    sets = db.rotation_sets()
    assert sets.counts().max() > 1
    alone_scene = [SceneObject("c", db, obj.mesh, _on_ground(obj))]
    alone = label_scene_grasps(alone_scene, GripperSpec(), SceneGraspConfig())
    assert alone.num_rotations == 12 and len(alone.pos_rotation_mask) == alone.num_pos
    assert np.all(alone.pos_rotation_mask & np.uint64(1))
    tall, tall_db = box
    scene = [
        SceneObject("c", db, obj.mesh, _on_ground(obj)),
        SceneObject("b", tall_db, tall.mesh, _on_ground(tall, (0.0, 0.055))),
    ]
    out = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    checker = SceneCollisionChecker(scene, GripperSpec(), SceneGraspConfig())
    T = scene[0].T_world_obj
    majors = db.major_grasps().transformed(T)
    removed = 0
    for p in np.flatnonzero((out.pos_object == 0) & ~out.pos_supplementary):
        g = int(np.argmin(np.linalg.norm(majors.points - out.pos_grasps.points[p], axis=1)))
        openings = rotated_openings(
            majors.approach[g : g + 1], majors.opening[g : g + 1], sets.index[g : g + 1], 12
        )[0]
        for k in np.flatnonzero(sets.valid()[g]):
            relative = (k - sets.index[g]) % 12
            pose = GraspBatch(
                majors.points[g : g + 1],
                majors.approach[g : g + 1],
                openings[k : k + 1],
                sets.depth[g, k : k + 1].astype(np.float64),
            ).poses()
            kept = bool(int(out.pos_rotation_mask[p]) >> int(relative) & 1)
            assert kept == (not checker.collides(pose, 0)[0])
            removed += not kept
    assert removed > 0  # the neighbour blocks some rotations of kept grasps


def test_relative_set_turns_the_bits_to_the_grasps_own_rotation() -> None:
    from graspnet2.labelling.scene_grasps import relative_set

    # absolute rotations 3, 4 and 11 of 12, seen from rotation 4: offsets -1 (= 11), 0 and 7
    assert relative_set((1 << 3) | (1 << 4) | (1 << 11), 4, 12) == (1 << 11) | 1 | (1 << 7)
    assert relative_set(0b101, 0, 12) == 0b101  # from rotation 0 nothing moves
    assert relative_set(1 << 40, 0, 36) == 0  # bits past N_r are not rotations


def test_fall_backs_carry_their_majors_valid_rotations_as_candidates(cylinder, low_box) -> None:
    """Beside the low neighbour, each of the cylinder's rescued (supplementary) positives has
    its major's valid rotations as candidates, relative to the major's own (bit 0 set), its
    checked set still bit 0 alone; a free major's candidates are its checked set (nothing left
    to check)."""
    from graspnet2.labelling.scene_grasps import relative_set

    obj, db = cylinder
    scene, _ = _beside_a_low_neighbour(obj, db, low_box)
    out = label_scene_grasps(scene, GripperSpec(), SceneGraspConfig())
    sets = db.rotation_sets()
    majors = db.major_grasps().transformed(scene[0].T_world_obj)
    fallbacks = np.flatnonzero(out.pos_supplementary & (out.pos_object == 0))
    assert len(fallbacks) and len(out.pos_rotation_candidates) == out.num_pos
    wider = 0
    for p in fallbacks:
        g = int(np.argmin(np.linalg.norm(majors.points - out.pos_grasps.points[p], axis=1)))
        expected = relative_set(int(sets.mask[g]), int(sets.index[g]), 12) | 1
        assert int(out.pos_rotation_candidates[p]) == expected
        assert int(out.pos_rotation_mask[p]) == 1
        wider += expected.bit_count() > 1
    assert wider > 0  # some majors had other valid rotations to pass on
    free = ~out.pos_supplementary
    assert np.array_equal(out.pos_rotation_candidates[free], out.pos_rotation_mask[free])
