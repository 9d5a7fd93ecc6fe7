"""Collision sweep and jaw closing, checked against python-fcl and analytic boxes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.geometry import GraspBatch, GripperSpec
from graspnet2.labelling.contacts import ContactConfig, close_jaws
from graspnet2.labelling.gripper_models import GripperCollisionModel, mesh_collision_object
from graspnet2.labelling.single_object import sweep_samples
from graspnet2.labelling.sweep import ApproachSweep, SweepConfig, opening_vectors


def _box(extents=(0.04, 0.04, 0.04)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def test_top_of_small_box_reaches_the_palm_limit() -> None:
    """Approaching a 40 mm cube from the top with a 60 mm gripper: the fingers straddle it and
    the palm stops the sweep at the finger length, for rotations aligned with the faces."""
    spec = GripperSpec()
    mesh = _box()
    sweep = ApproachSweep(spec, 36, SweepConfig())
    dense = sweep_samples(mesh, SweepConfig(), np.random.default_rng(0))
    d = sweep.deepest(dense, np.array([0, 0, 0.02]), np.array([0, 0, 1.0]))
    cfg = SweepConfig()
    assert d[0] == pytest.approx(spec.finger_length_m - cfg.clearance_m, abs=1e-9)
    # at 45 degrees the cube's diagonal (56.6 mm) plus margins no longer fits a 60 mm opening
    # comfortably but still does; the fingers must never be deeper than the palm allows
    assert np.all(d <= spec.finger_length_m + 1e-9)


def test_wide_box_blocks_the_fingers() -> None:
    """A 100 mm wide slab approached on its broad face: the fingers land on the surface."""
    spec = GripperSpec()
    mesh = _box((0.1, 0.1, 0.03))
    sweep = ApproachSweep(spec, 36, SweepConfig())
    dense = sweep_samples(mesh, SweepConfig(), np.random.default_rng(0))
    d = sweep.deepest(dense, np.array([0, 0, 0.015]), np.array([0, 0, 1.0]))
    assert np.all(d < 0.002)


def _first_collision_depth(model, obj, p, n, r, d_from, step=0.00025, d_to=0.08) -> float:
    """Deepest collision-free approach found by stepping python-fcl from d_from."""
    d = d_from
    while d < d_to:
        g = GraspBatch.create(p[None], n[None], r[None], d + step)
        if model.collides(g.poses()[0], obj):
            return d
        d += step
    return d_to


def test_sweep_agrees_with_fcl_on_random_points() -> None:
    """The sweep is never deeper than python-fcl allows and usually only slightly conservative.

    Ground truth: starting at the sweep's d_deepest (which must itself be collision-free),
    step the fcl gripper deeper until it first collides.
    """
    rng = np.random.default_rng(3)
    spec = GripperSpec()
    mesh = trimesh.creation.capsule(height=0.05, radius=0.02)
    cfg = SweepConfig()
    sweep = ApproachSweep(spec, 12, cfg)
    dense = sweep_samples(mesh, cfg, rng)
    points, faces = trimesh.sample.sample_surface(mesh, 25, seed=5)
    normals = mesh.face_normals[faces]
    model = GripperCollisionModel(spec)
    obj = mesh_collision_object(mesh)
    gaps = []
    for p, n in zip(points, normals, strict=True):
        d = sweep.deepest(dense, p, n)
        r = opening_vectors(n, sweep.angles)
        for k in range(len(d)):
            if not (0.0 < d[k] < 0.07):
                continue
            g = GraspBatch.create(p[None], n[None], r[k : k + 1], d[k])
            assert not model.collides(g.poses()[0], obj), "sweep depth collides in fcl"
            gaps.append(_first_collision_depth(model, obj, p, n, r[k], d[k]) - d[k])
    gaps = np.array(gaps)
    assert len(gaps) > 100
    assert np.median(gaps) < 0.002  # conservative by about clearance + margin, not more
    # The rest are grazing cases: a finger passing within the footprint margin (1.7 mm) of a
    # side wall parallel to the approach is treated as blocked; fcl lets it slide on. That is
    # the intended conservative side of the approximation.
    assert np.mean(gaps < 0.005) > 0.8


def test_close_jaws_on_box_gives_face_contacts() -> None:
    spec = GripperSpec()
    mesh = _box()
    g = GraspBatch.create([[0, 0, 0.02]], [[0, 0, 1.0]], [[1.0, 0, 0]], 0.03)
    contacts = close_jaws(mesh, g, spec, ContactConfig())
    assert contacts.valid[0]
    assert contacts.width[0] == pytest.approx(0.04, abs=1e-9)
    xs = sorted(contacts.points[0, :, 0])
    assert xs == pytest.approx([-0.02, 0.02])
    assert np.allclose(np.abs(contacts.normals[0, :, 0]), 1.0)
    pad = close_jaws(mesh, g, spec, ContactConfig(pad_contacts=True))
    assert pad.points.shape == (1, 2 * ContactConfig().max_rays_per_pad, 3)
    # every pad ray touches the flat face at once, so the patch spans the finger's width
    assert np.ptp(pad.points[0, :, 1]) > 0.5 * spec.finger_width_m


def test_close_jaws_rejects_nothing_between_the_fingers() -> None:
    spec = GripperSpec()
    mesh = _box()
    g = GraspBatch.create([[0, 0, 0.5]], [[0, 0, 1.0]], [[1.0, 0, 0]], 0.03)
    assert not close_jaws(mesh, g, spec, ContactConfig()).valid[0]


def test_curved_surface_is_touched_at_its_widest_point() -> None:
    """A 9 mm radius marker lying along y, grasped from the top across x: the dense ray rows
    within the pad compliance put both contacts at the equator (normals horizontal); with
    coarse rows (5.6 mm apart) the nearest row tilts the normals."""
    spec = GripperSpec()
    marker = trimesh.creation.cylinder(radius=0.009, height=0.12, sections=256)
    marker.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    # depth chosen so that no coarse ray row passes through the equator
    g = GraspBatch.create([[0, 0, 0.009]], [[0, 0, 1.0]], [[1.0, 0, 0]], 0.0385)
    coarse_only = close_jaws(marker, g, spec, ContactConfig(rays_along_length=8))
    refined = close_jaws(marker, g, spec, ContactConfig())
    assert refined.valid[0]
    tilt = np.degrees(np.arcsin(np.abs(refined.normals[0, :, 2])))
    assert np.all(tilt < 3.0)
    assert np.allclose(refined.points[0, :, 2], 0.0, atol=0.0006)
    assert refined.width[0] == pytest.approx(0.018, abs=2e-4)
    coarse_tilt = np.degrees(np.arcsin(np.abs(coarse_only.normals[0, :, 2])))
    assert np.all(coarse_tilt > 5.0)


def test_direct_embree_hits_equal_trimesh_intersects_id(monkeypatch) -> None:
    """Closing casts on trimesh's Embree scene itself; without Embree it takes trimesh's own
    ``intersects_id``. Both must give the same contacts on a curved, many-faced mesh."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    rng = np.random.default_rng(0)
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = 0.02 * normals
    opening = np.cross(normals, rng.normal(size=(200, 3)))
    opening /= np.linalg.norm(opening, axis=1, keepdims=True)
    grasps = GraspBatch(points, normals, opening, np.full(200, 0.015))
    direct = close_jaws(mesh, grasps, GripperSpec(), ContactConfig())
    monkeypatch.setattr(trimesh.ray, "has_embree", False)
    through_trimesh = close_jaws(mesh, grasps, GripperSpec(), ContactConfig())
    assert direct.valid.sum() > 150
    assert np.array_equal(direct.valid, through_trimesh.valid)
    assert np.array_equal(direct.points, through_trimesh.points)
    assert np.array_equal(direct.normals, through_trimesh.normals)
    assert np.array_equal(direct.width, through_trimesh.width)
