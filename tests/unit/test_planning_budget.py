"""The per-object work budget of label generation: a major budget plans a prefix of the sampled
points exactly as the full plan does, a candidate bound keeps every s-th rotation of every
point, and the per-object fall-back bound lowers the per-major one to what fits."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.geometry import GripperSpec
from graspnet2.labelling import LabellingConfig, plan_object
from graspnet2.labelling.config import rotation_stride, supplementary_cap, supplementary_steps
from graspnet2.labelling.label_transfer import LabelTransferConfig, transfer_object
from graspnet2.labelling.sweep import opening_vectors, rotation_angles
from graspnet2.objects import ObjectMesh

# a 30 mm ball fits the 60 mm gripper in every rotation: nearly every point is a major
BASE = dict(num_points=80, num_rotations=8, d_min_m=0.010, supplementary_step_m=0.002)


@pytest.fixture(scope="module")
def ball() -> ObjectMesh:
    return ObjectMesh("ball", trimesh.creation.icosphere(subdivisions=2, radius=0.015))


@pytest.fixture(scope="module")
def full(ball):
    return plan_object(ball, GripperSpec(), LabellingConfig(**BASE), np.random.default_rng(4))


def test_a_major_budget_plans_a_prefix_of_the_points_exactly(ball, full) -> None:
    assert full.num_major > 40  # the budget below binds
    budgeted = plan_object(
        ball, GripperSpec(), LabellingConfig(**BASE, max_majors=23), np.random.default_rng(4)
    )
    counts = budgeted.meta["counts"]
    assert budgeted.num_major == counts["major"] == 23
    planned = counts["points_planned"]
    # the loop stops at the point that brings the 23rd major, inside the first chunk or not
    assert budgeted.major_sample_index[-1] == planned - 1
    assert counts["points"] == 80 and planned < 80
    # the same majors, fall-backs and negatives as the full plan over those points
    first = full.major_sample_index < planned
    assert np.array_equal(budgeted.major_sample_index, full.major_sample_index[first])
    for field in ("major_points", "major_opening", "major_depth", "major_score", "major_q_fc"):
        assert np.array_equal(getattr(budgeted, field), getattr(full, field)[first]), field
    n_supp = full.supp_offsets[np.flatnonzero(first)[-1] + 1]
    assert np.array_equal(budgeted.supp_depth, full.supp_depth[:n_supp])
    assert np.array_equal(budgeted.supp_score, full.supp_score[:n_supp])
    full_negatives = {tuple(p) for p in np.round(full.neg_points, 12)}
    assert {tuple(p) for p in np.round(budgeted.neg_points, 12)} <= full_negatives
    assert counts["negative"] == planned - 23


def test_a_budget_larger_than_the_majors_changes_nothing(ball, full) -> None:
    loose = plan_object(
        ball, GripperSpec(), LabellingConfig(**BASE, max_majors=10_000), np.random.default_rng(4)
    )
    assert loose.meta["counts"]["points_planned"] == 80
    assert np.array_equal(loose.major_points, full.major_points)
    assert np.array_equal(loose.supp_depth, full.supp_depth)


def test_the_per_object_fall_back_bound_lowers_the_per_major_one(ball, full) -> None:
    per_major = np.diff(full.supp_offsets)
    budget = 3 * full.num_major
    capped = plan_object(
        ball,
        GripperSpec(),
        LabellingConfig(**BASE, max_supplementary_per_object=budget),
        np.random.default_rng(4),
    )
    k = capped.meta["counts"]["supplementary_per_major"]
    assert k is not None and 2 <= k < per_major.max()
    assert np.array_equal(capped.major_points, full.major_points)  # majors do not change
    assert len(capped.supp_depth) <= budget
    assert np.diff(capped.supp_offsets).max() <= k
    # fall-backs are a subset of the full grid's, major by major
    for g in range(capped.num_major):
        a = capped.supp_depth[capped.supp_offsets[g] : capped.supp_offsets[g + 1]]
        b = full.supp_depth[full.supp_offsets[g] : full.supp_offsets[g + 1]]
        assert set(np.round(a, 9)) <= set(np.round(b, 9))


def test_supplementary_cap_is_the_largest_bound_that_fits() -> None:
    steps = np.array([0, 3, 10, 20])
    assert supplementary_cap(steps, 12, None) == 12  # no per-object bound
    assert supplementary_cap(steps, 12, 1000) == 12  # fits already
    assert supplementary_cap(steps, None, 33) is None  # every step fits (33 candidates)
    # k = 8: 0 + 3 + 8 + 8 = 19 fits 20, k = 9 needs 21
    assert supplementary_cap(steps, 12, 20) == 8
    assert len(supplementary_steps(steps, 8)[0]) == 19
    assert supplementary_cap(steps, None, 20) == 8
    assert supplementary_cap(steps, 12, 3) == 2  # never below D_min and the deepest step
    assert supplementary_cap(np.zeros(0, int), 12, 5) == 12


def test_budget_options_are_validated() -> None:
    with pytest.raises(ValueError, match="max_majors"):
        LabellingConfig(max_majors=0)
    with pytest.raises(ValueError, match="max_supplementary_per_object"):
        LabellingConfig(max_supplementary_per_object=1)


def test_label_transfer_spacing_follows_the_planned_points(ball, full) -> None:
    budgeted = plan_object(
        ball, GripperSpec(), LabellingConfig(**BASE, max_majors=20), np.random.default_rng(4)
    )
    rng = np.random.default_rng(0)
    cfg = LabelTransferConfig()
    a = transfer_object(ball.mesh, np.eye(4), full.meta, cfg, rng)
    b = transfer_object(ball.mesh, np.eye(4), budgeted.meta, cfg, rng)
    planned = budgeted.meta["counts"]["points_planned"]
    assert a.spacing_m == pytest.approx(np.sqrt(ball.mesh.area / 80))
    assert b.spacing_m == pytest.approx(np.sqrt(ball.mesh.area / planned))
    assert b.spacing_m > a.spacing_m


def _rotation_index(db, num_rotations: int) -> np.ndarray:
    """Which of the N_r rotations each major's opening vector is."""
    angles = rotation_angles(num_rotations)
    out = []
    for n, r in zip(db.major_approach, db.major_opening, strict=True):
        cands = opening_vectors(n, angles)
        out.append(int(np.argmax(np.abs(cands @ r))))
    return np.array(out)


def test_a_candidate_bound_keeps_every_point_and_every_s_th_rotation(ball, full) -> None:
    valid = full.meta["counts"]["valid_rotations"]
    assert rotation_stride(valid, None) == 1 and rotation_stride(valid, valid) == 1
    assert rotation_stride(valid, valid - 1) == 2
    thinned = plan_object(
        ball,
        GripperSpec(),
        LabellingConfig(**BASE, max_candidates=valid // 3),
        np.random.default_rng(4),
    )
    counts = thinned.meta["counts"]
    assert counts["rotation_stride"] == rotation_stride(valid, valid // 3) >= 3
    assert counts["points_planned"] == 80  # no point is dropped
    assert counts["valid_rotations"] <= valid // 3 + 80
    stride = counts["rotation_stride"]
    assert np.all(_rotation_index(thinned, BASE["num_rotations"]) % stride == 0)
    # the full plan's majors use other rotations too: the bound is what restricts them
    assert np.any(_rotation_index(full, BASE["num_rotations"]) % stride != 0)
    # a point whose full-plan major sits on a kept rotation keeps that very grasp
    kept = _rotation_index(full, BASE["num_rotations"]) % stride == 0
    same = np.isin(full.major_sample_index[kept], thinned.major_sample_index)
    assert same.all()
    rows = np.searchsorted(thinned.major_sample_index, full.major_sample_index[kept])
    assert np.allclose(thinned.major_score[rows], full.major_score[kept])
    with pytest.raises(ValueError, match="max_candidates"):
        LabellingConfig(max_candidates=0)
