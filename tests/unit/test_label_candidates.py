"""Label generation's grasps as agreement-study sources: unchecked candidates drawn like
single-object planning draws them, and the view's label grasps."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.eval.agreement import study_view
from graspnet2.eval.judges.analytic import GraspCheckConfig
from graspnet2.eval.label_candidates import (
    CANDIDATES,
    POSITIVES,
    LabelCandidateConfig,
    label_sources,
    object_candidates,
)
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.sweep import (
    ApproachSweep,
    SweepConfig,
    opening_vectors,
    rotation_angles,
)
from graspnet2.objects import ObjectMesh
from graspnet2.sim.trial import SceneTrials, TrialConfig
from tests.unit.test_agreement import BOX, _box_scene, _sample_of_the_box

GRIPPER = GripperSpec()


def _candidates(config: LabelCandidateConfig, seed: int = 0):
    box = ObjectMesh("box", trimesh.creation.box(extents=BOX))
    return box, object_candidates(box, GRIPPER, config, np.random.default_rng(seed))


def test_candidates_are_swept_rotations_deeper_than_d_min() -> None:
    config = LabelCandidateConfig(points_per_object=40)
    box, c = _candidates(config)
    assert 0 < len(c) <= 40
    # on the box's surface, approach = the outward face normal
    half = np.asarray(BOX) / 2
    assert np.allclose(np.max(np.abs(c.points) - half, axis=1), 0.0, atol=1e-6)
    assert np.allclose(np.abs(c.approach).max(axis=1), 1.0)
    assert (c.depth > config.d_min_m).all()
    # the opening is one of the N_r rotations about n, at that rotation's deepest
    # collision-free depth (another dense sampling of the surface: within 2 mm)
    sweep = ApproachSweep(GRIPPER, config.num_rotations, config.sweep)
    dense = np.concatenate([box.mesh.sample(20000), box.mesh.vertices])
    for i in range(len(c)):
        rotations = opening_vectors(c.approach[i], rotation_angles(config.num_rotations))
        k = int(np.argmax(np.abs(rotations @ c.opening[i])))
        assert abs(rotations[k] @ c.opening[i]) == pytest.approx(1.0, abs=1e-9)
        d = sweep.deepest(dense, c.points[i], c.approach[i])
        assert d[k] == pytest.approx(c.depth[i], abs=2e-3)
    # reproducible from the generator alone
    _, again = _candidates(config)
    assert np.array_equal(again.points, c.points) and np.array_equal(again.depth, c.depth)
    _, other = _candidates(config, seed=1)
    assert not np.array_equal(other.points, c.points)


def test_no_candidate_where_no_rotation_goes_deeper_than_d_min() -> None:
    config = LabelCandidateConfig(points_per_object=20, d_min_m=0.2, sweep=SweepConfig())
    _, c = _candidates(config)
    assert len(c) == 0


def test_label_sources_draw_the_view_labels_and_candidates_in_the_world_frame() -> None:
    sample = _sample_of_the_box()
    objects, T = _box_scene()
    T = T.copy()
    T[0, 0, 3] = 0.1  # the settled scene moved the box: candidates follow it
    config = LabelCandidateConfig(positives_per_view=3, candidates_per_view=4)
    drawn = label_sources(sample, objects, T, GRIPPER, config, np.random.default_rng(0))
    assert set(drawn) == {POSITIVES, CANDIDATES}
    assert len(drawn[POSITIVES]) == 1  # the view has one label grasp
    assert np.allclose(drawn[POSITIVES].points[0], sample.grasps["points"][0], atol=1e-6)
    cand = drawn[CANDIDATES]
    assert len(cand) == 4
    local = cand.points - T[0, :3, 3]
    assert (np.abs(local) <= np.asarray(BOX) / 2 + 1e-6).all()


def test_study_view_executes_every_drawn_grasp() -> None:
    sample = _sample_of_the_box()
    objects, _ = _box_scene()
    config = LabelCandidateConfig(positives_per_view=1, candidates_per_view=3)

    def sources(T):
        return label_sources(sample, objects, T, GRIPPER, config, np.random.default_rng(0))

    view = study_view(
        sample,
        {},
        objects,
        GRIPPER,
        GraspCheckConfig(),
        lambda objs, T: SceneTrials(objs, T, GRIPPER, TrialConfig()),
        top_k=1,  # planners only: every drawn grasp of a source is studied
        sources=sources,
    )
    names = [r["planner"] for r in view["records"]]
    assert names.count(POSITIVES) == 1 and names.count(CANDIDATES) == 3
    label = next(r for r in view["records"] if r["planner"] == POSITIVES)
    assert label["sim"]["success"] and label["check"]["labels"] == "positive"


def test_config_is_validated_and_read_from_a_database() -> None:
    with pytest.raises(ValueError):
        LabelCandidateConfig(points_per_object=0)
    c = LabelCandidateConfig.from_labelling(
        {"num_rotations": 12, "d_min_m": 0.02, "sweep": {"cell_size_m": 0.002}},
        candidates_per_view=5,
    )
    assert c.num_rotations == 12 and c.sweep.cell_size_m == 0.002 and c.candidates_per_view == 5
