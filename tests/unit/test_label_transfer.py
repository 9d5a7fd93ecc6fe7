"""Label transfer: same object only, normal agreement, radius, and every kept grasp passes the
labels' analytic check at its observed point."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.label_transfer import (
    LabelTransferConfig,
    transfer_labels,
    transfer_object,
)
from graspnet2.labelling.point_labels import label_view
from graspnet2.labelling.scene_grasps import (
    SceneCollisionChecker,
    SceneGraspConfig,
    SceneObject,
    label_scene_grasps,
)
from graspnet2.labelling.single_object import plan_object
from graspnet2.objects import ObjectMesh

EXTENTS = (0.03, 0.05, 0.07)


@pytest.fixture(scope="module")
def scene():
    """One planned box resting on the ground, its scene grasps and dense surface points."""
    gripper = GripperSpec()
    mesh = trimesh.creation.box(extents=EXTENTS)
    obj = ObjectMesh("box", mesh, (trimesh.creation.box(extents=EXTENTS),))
    db = plan_object(
        obj, gripper, LabellingConfig(num_points=80, num_rotations=12), np.random.default_rng(0)
    )
    T = np.eye(4)
    T[2, 3] = EXTENTS[2] / 2  # resting on its smallest face, long axis up
    objects = [SceneObject("box", db, mesh, T)]
    checker = SceneCollisionChecker(objects, gripper, SceneGraspConfig())
    grasps = label_scene_grasps(objects, gripper, SceneGraspConfig(), checker)
    assert grasps.num_pos > 5
    pts, _ = trimesh.sample.sample_surface(mesh, 6000, seed=1)
    points_world = pts + T[:3, 3]
    points_world = points_world[points_world[:, 2] > 1e-3]  # the bottom face is not seen
    cfg = LabelTransferConfig()
    tobj = transfer_object(mesh, T, db.meta, cfg, np.random.default_rng(2))
    return gripper, objects, checker, grasps, points_world, tobj, T


def _run(scene, config, segment=None):
    gripper, _, checker, grasps, points, tobj, _ = scene
    segment = np.zeros(len(points), dtype=np.int16) if segment is None else segment
    return transfer_labels(
        points, segment, grasps, [tobj], checker, gripper, config, np.random.default_rng(3)
    )


def test_candidates_respect_radius_and_normal_agreement(scene):
    gripper, _, _, grasps, points, tobj, _ = scene
    cfg = LabelTransferConfig(check=False)
    out = _run(scene, cfg)
    assert out.candidates > 50 and len(out.index) == out.candidates
    pos = grasps.pos_grasps
    d = np.linalg.norm(points[out.index, None] - pos.points[None], axis=2)
    nearest = np.argmin(d, axis=1)
    assert np.all(d.min(axis=1) <= tobj.radius_m(cfg) + 1e-9)
    # every transferred approach is the surface normal there, within the angle of its source
    normals = tobj.normals_world(points[out.index])
    assert np.allclose(out.approach, normals, atol=1e-6)
    cos = np.einsum("ki,ki->k", out.approach, pos.approach[nearest])
    assert np.all(cos >= np.cos(np.deg2rad(cfg.max_normal_angle_deg)) - 1e-6)
    # openings are unit and orthogonal to the new approach
    assert np.allclose(np.linalg.norm(out.opening, axis=1), 1.0)
    assert np.allclose(np.einsum("ki,ki->k", out.opening, out.approach), 0.0, atol=1e-6)
    # a smaller radius gives fewer candidates; all of them within it
    small = _run(scene, LabelTransferConfig(check=False, min_radius_m=5e-4, max_radius_m=5e-4))
    assert 0 < small.candidates < out.candidates
    # points of a face whose normal disagrees with every positive's approach take nothing:
    # a tight angle leaves only points on faces that carry a positive
    tight = _run(scene, LabelTransferConfig(check=False, max_normal_angle_deg=1.0))
    normals = tobj.normals_world(points[tight.index])
    assert np.all(np.abs(normals).max(axis=1) > 0.999)  # box faces only, no edge mix-ups


def test_points_of_another_object_take_nothing(scene):
    points = scene[4]
    segment = np.ones(len(points), dtype=np.int16)  # every point is object 1's
    out = _run(scene, LabelTransferConfig(check=False), segment)
    assert out.candidates == 0 and len(out.index) == 0
    ground = np.full(len(points), -1, dtype=np.int16)
    assert _run(scene, LabelTransferConfig(check=False), ground).candidates == 0


def test_every_transferred_positive_passes_the_analytic_check(scene):
    from graspnet2.eval.judges.analytic import CheckScene, GraspCheckConfig, GraspChecker
    from graspnet2.geometry.grasp import GraspBatch

    gripper, objects, _, _, points, _, T = scene
    out = _run(scene, LabelTransferConfig())
    assert out.checked == out.candidates > 50
    assert 0 < len(out.index) <= out.checked
    unchecked = _run(scene, LabelTransferConfig(check=False))
    # the project's evaluation check (eval.judges.analytic), independent of the transfer code
    db = objects[0].db
    obj = ObjectMesh("box", objects[0].mesh)
    config = GraspCheckConfig.from_labelling(db.meta["labelling"])
    checker = GraspChecker(CheckScene((obj,), T[None]), gripper, config)
    depth = scene[3].pos_grasps.depth
    kept = GraspBatch.create(
        points[out.index], out.approach, out.opening, _source_depth(scene, out, depth)
    )
    verdict = checker.check(kept)
    assert verdict.positive.all()
    assert np.allclose(verdict.score, out.score, atol=1e-6)
    # the candidates the check dropped fail the evaluation check too
    dropped = np.setdiff1d(unchecked.index, out.index)
    if len(dropped):
        rows = np.searchsorted(unchecked.index, dropped)
        batch = GraspBatch.create(
            points[dropped],
            unchecked.approach[rows],
            unchecked.opening[rows],
            _source_depth(scene, unchecked, depth)[rows],
        )
        assert not checker.check(batch).positive.any()


def _source_depth(scene, out, depth):
    """The depth of each transferred point's source grasp (the nearest positive)."""
    pos = scene[3].pos_grasps.points
    d = np.linalg.norm(scene[4][out.index, None] - pos[None], axis=2)
    return depth[np.argmin(d, axis=1)]


def test_label_view_writes_transferred_rows(scene):
    _, _, _, grasps, points, _, _ = scene
    out = _run(scene, LabelTransferConfig())
    segment = np.zeros(len(points), dtype=np.int16)
    cloud = label_view(points, segment, grasps, 0.001, out)
    rows = out.index
    assert np.all(cloud.labels[rows, 6] == 1) and np.all(cloud.masks[rows] == 1)
    assert np.allclose(cloud.labels[rows, 7], out.score)
    # the transferred rows stay observed object points (source 1), the rest is untouched
    assert np.all(cloud.source[rows] == 1)
    others = np.setdiff1d(np.arange(len(points)), rows)
    assert np.all(cloud.masks[others] == 0)
    plain = label_view(points, segment, grasps, 0.001)
    assert len(plain.points_world) == len(cloud.points_world)


def test_transfer_config_validation():
    with pytest.raises(ValueError, match="radius"):
        LabelTransferConfig(min_radius_m=0.005, max_radius_m=0.001)
    with pytest.raises(ValueError, match="angle"):
        LabelTransferConfig(max_normal_angle_deg=0)
    with pytest.raises(ValueError, match="max_checks"):
        LabelTransferConfig(max_checks_per_view=0)


def test_transferred_rotation_sets_hold_only_rotations_that_pass_re_anchored(scene):
    """Give every scene positive a full rotation set: a transferred point keeps bit 0 and
    exactly the other rotations that pass the labels' check at the new point."""
    import dataclasses

    from graspnet2.geometry.grasp import GraspBatch
    from graspnet2.labelling.label_transfer import check_reanchored

    gripper, _, checker, grasps, points, tobj, _ = scene
    full = np.full(grasps.num_pos, np.uint64(2**12 - 1))
    wide = dataclasses.replace(grasps, pos_rotation_mask=full, num_rotations=12)
    out = transfer_labels(
        points,
        np.zeros(len(points), np.int16),
        wide,
        [tobj],
        checker,
        gripper,
        LabelTransferConfig(),
        np.random.default_rng(3),
    )
    assert len(out.index) and out.rotation_mask is not None
    assert np.all(out.rotation_mask & np.uint64(1))
    depth = _source_depth(scene, out, grasps.pos_grasps.depth)
    kept_other = 0
    for j in range(1, 12):
        angle = np.pi * j / 12
        turned = np.cos(angle) * out.opening + np.sin(angle) * np.cross(out.approach, out.opening)
        batch = GraspBatch(points[out.index], out.approach, turned, depth)
        ok, _ = check_reanchored(batch, np.zeros(len(batch), np.int64), [tobj], checker, gripper)
        bit = ((out.rotation_mask >> np.uint64(j)) & np.uint64(1)).astype(bool)
        assert np.array_equal(bit, ok), j
        kept_other += int(bit.sum())
    assert kept_other > 0


def test_fall_back_rotation_sets_keep_exactly_the_candidates_that_pass_at_their_depth(scene):
    """Mark every other scene positive a fall-back with every rotation as a candidate: each
    keeps bit 0 and exactly the rotations that pass the labels' check at its own depth; the
    others (majors) keep their sets untouched."""
    import dataclasses

    from graspnet2.geometry.grasp import GraspBatch
    from graspnet2.labelling.label_transfer import check_fallback_rotation_sets, check_reanchored

    gripper, _, checker, grasps, _, tobj, _ = scene
    fallback = np.arange(grasps.num_pos) % 2 == 0
    marked = dataclasses.replace(
        grasps,
        pos_supplementary=fallback,
        pos_rotation_mask=np.ones(grasps.num_pos, np.uint64),
        pos_rotation_candidates=np.full(grasps.num_pos, np.uint64(2**12 - 1)),
        num_rotations=12,
    )
    out = check_fallback_rotation_sets(marked, [tobj], checker, gripper)
    assert np.all(out.pos_rotation_mask[~fallback] == 1)  # the majors: unchanged
    assert np.all(out.pos_rotation_mask & np.uint64(1))
    pos, kept_other = grasps.pos_grasps, 0
    for j in range(1, 12):
        angle = np.pi * j / 12
        turned = np.cos(angle) * pos.opening + np.sin(angle) * np.cross(pos.approach, pos.opening)
        batch = GraspBatch(pos.points, pos.approach, turned, pos.depth)
        ok, _ = check_reanchored(batch, grasps.pos_object, [tobj], checker, gripper)
        bit = ((out.pos_rotation_mask >> np.uint64(j)) & np.uint64(1)).astype(bool)
        assert np.array_equal(bit[fallback], ok[fallback]), j
        kept_other += int(bit[fallback].sum())
    assert kept_other > 0
    # without candidates (a SceneGrasps from before them) nothing changes
    bare = dataclasses.replace(marked, pos_rotation_candidates=np.zeros(0, np.uint64))
    assert check_fallback_rotation_sets(bare, [tobj], checker, gripper) is bare
