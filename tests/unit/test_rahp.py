"""Recall at high precision: the threshold sweep, label matching, and the evaluation loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from graspnet2.data.schema import PointSource, SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import PlannerInput
from graspnet2.eval.judges.analytic import GraspCheck, Outcome
from graspnet2.eval.judges.scenes import SceneBuilder
from graspnet2.eval.rahp import (
    LabelGrasps,
    RahpConfig,
    RahpResult,
    evaluate_rahp,
    match_labels,
    planner_input,
    pr_curve,
)
from graspnet2.geometry import GripperSpec
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.labelling import LabellingConfig, plan_object
from graspnet2.labelling.point_labels import label_view
from graspnet2.labelling.scene_grasps import SceneGraspConfig, SceneObject, label_scene_grasps
from graspnet2.objects import ObjectMesh
from graspnet2.vis.plots import plot_pr_curves

GRIPPER = GripperSpec()


# ------------------------------------------------------------------------------ the sweep
def test_pr_curve_arithmetic() -> None:
    conf = np.array([0.6, 0.9, 0.7, 0.8])
    positive = np.array([True, True, False, True])
    # labels found at confidence 0.9, 0.6 and 0.8; one never found
    labels = np.array([0.9, 0.6, -np.inf, 0.8])
    curve = pr_curve(conf, positive, labels)
    np.testing.assert_allclose(curve.thresholds, [0.9, 0.8, 0.7, 0.6])
    np.testing.assert_allclose(curve.precision, [1.0, 1.0, 2 / 3, 3 / 4])
    np.testing.assert_allclose(curve.recall, [0.25, 0.5, 0.5, 0.75])
    np.testing.assert_array_equal(curve.num_predictions, [1, 2, 3, 4])
    assert curve.recall_at_precision(0.99) == (0.5, 0.8, 1.0)
    assert curve.recall_at_precision(0.7) == (0.75, 0.6, 0.75)
    assert curve.average_precision() == pytest.approx(0.25 + 0.25 + 0.25 * 0.75)

    result = RahpResult.from_records([], RahpConfig())
    assert np.isnan(result.rahp) and result.threshold is None


def test_pr_curve_ties_and_an_unreached_target() -> None:
    curve = pr_curve(np.array([0.5, 0.5, 0.2]), np.array([True, False, True]), np.array([0.5]))
    np.testing.assert_allclose(curve.thresholds, [0.5, 0.2])
    np.testing.assert_allclose(curve.precision, [0.5, 2 / 3])  # the tie is one threshold
    np.testing.assert_allclose(curve.recall, [1.0, 1.0])
    recall, threshold, precision = curve.recall_at_precision(0.99)
    assert recall == 0.0 and threshold is None and np.isnan(precision)
    # equal recall at several feasible thresholds: the lowest one is reported
    flat = pr_curve(np.array([0.9, 0.8]), np.array([True, True]), np.array([0.9]))
    assert flat.recall_at_precision(0.99) == (1.0, 0.8, 1.0)
    with pytest.raises(EvaluationError, match="differ"):
        pr_curve(np.zeros(2), np.zeros(3, bool), np.zeros(0))


# ------------------------------------------------------------------------------ matching
def _labels(n: int = 1) -> LabelGrasps:
    return LabelGrasps(
        points=np.zeros((n, 3)),
        approach=np.tile([0.0, 0.0, 1.0], (n, 1)),
        opening=np.tile([1.0, 0.0, 0.0], (n, 1)),
        object_index=np.zeros(n, dtype=np.int64),
        num_scene=n,
    )


def _predicted(points, approach, opening, conf) -> GraspSet:
    return GraspSet.create(points, approach, opening, 0.02, 0.06, conf, category_prob=conf)


def _check(positive, objects) -> GraspCheck:
    positive = np.asarray(positive, dtype=bool)
    k = len(positive)
    outcome = np.where(positive, Outcome.POSITIVE, Outcome.COLLISION).astype(np.int8)
    return GraspCheck(~positive, np.asarray(objects), np.ones(k), np.ones(k), np.ones(k), outcome)


def _found(points, approach, opening, positive=None, objects=None, **config) -> bool:
    k = len(points)
    pred = _predicted(points, approach, opening, np.linspace(0.9, 0.5, k))
    check = _check([True] * k if positive is None else positive, objects or [0] * k)
    best = match_labels(_labels(), pred, check, RahpConfig(**config))
    return bool(np.isfinite(best[0]))


def _rot(axis: str, deg: float, v) -> list[float]:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    R = {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }
    return (R[axis] @ np.asarray(v, float)).tolist()


def test_matching_tolerances() -> None:
    up, x = [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]
    assert _found([[0.009, 0, 0]], [up], [x])  # 9 mm: inside the default 10 mm
    assert not _found([[0.011, 0, 0]], [up], [x])  # 11 mm: outside
    assert _found([[0.011, 0, 0]], [up], [x], position_tol_m=0.012)
    assert _found([[0, 0, 0]], [up], [[-1.0, 0, 0]])  # r ~ -r
    assert _found([[0, 0, 0]], [up], [_rot("z", 150.0, x)])  # 30 deg from -r
    assert _found([[0, 0, 0]], [up], [_rot("z", 25.0, x)])
    assert not _found([[0, 0, 0]], [up], [_rot("z", 35.0, x)])
    assert _found([[0, 0, 0]], [_rot("x", 25.0, up)], [x])  # tilted about r
    assert not _found([[0, 0, 0]], [_rot("x", 35.0, up)], [x])
    assert _found([[0, 0, 0]], [_rot("x", 35.0, up)], [x], approach_tol_deg=40)
    # tilted about y: n and r both turn 35 degrees
    assert not _found([[0, 0, 0]], [_rot("y", 35.0, up)], [_rot("y", 35.0, x)], approach_tol_deg=40)
    assert _found(
        [[0, 0, 0]],
        [_rot("y", 35.0, up)],
        [_rot("y", 35.0, x)],
        approach_tol_deg=40,
        opening_tol_deg=40,
    )
    assert not _found([[0, 0, 0]], [[0, 0, -1.0]], [x])  # the opposite approach
    # only POSITIVE predictions on the label's object find it
    assert not _found([[0, 0, 0]], [up], [x], positive=[False])
    assert not _found([[0, 0, 0]], [up], [x], objects=[1])
    assert _found([[0, 0, 0]], [up], [x], objects=[1], same_object=False)


def test_a_label_keeps_its_best_matching_confidence() -> None:
    up, x = [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]
    pred = _predicted(
        [[0.001, 0, 0], [0.002, 0, 0], [0.05, 0, 0]], [up] * 3, [x] * 3, [0.3, 0.6, 0.9]
    )
    check = _check([True, True, True], [0, 0, 0])
    np.testing.assert_allclose(match_labels(_labels(2), pred, check, RahpConfig()), [0.6, 0.6])
    no_pos = _check([False, False, False], [0, 0, 0])
    assert np.all(np.isneginf(match_labels(_labels(2), pred, no_pos, RahpConfig())))


# ------------------------------------------------------------------------------ the loop
def _on_ground(obj: ObjectMesh, xy) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = xy
    T[2, 3] = -obj.mesh.bounds[0, 2]
    return T


class _DictObjectSet:
    def __init__(self, objects: dict[str, ObjectMesh]) -> None:
        self.objects = objects

    def names(self) -> list[str]:
        return sorted(self.objects)

    def load(self, name: str) -> ObjectMesh:
        return self.objects[name]


@pytest.fixture(scope="module")
def dataset():
    """Two boxes resting side by side, labelled by Algorithm 1; three views: one sees every
    label grasp point, one half of them, one none."""
    cfg = LabellingConfig(num_points=60, num_rotations=8)
    objs = (
        ObjectMesh("a", trimesh.creation.box(extents=(0.04, 0.04, 0.06))),
        ObjectMesh("b", trimesh.creation.box(extents=(0.03, 0.03, 0.03))),
    )
    poses = np.stack([_on_ground(objs[0], (0.0, 0.0)), _on_ground(objs[1], (0.0, 0.06))])
    scene = [
        SceneObject(o.name, plan_object(o, GRIPPER, cfg, np.random.default_rng(i)), o.mesh, T)
        for i, (o, T) in enumerate(zip(objs, poses, strict=True))
    ]
    grasps = label_scene_grasps(scene, GRIPPER, SceneGraspConfig())
    g = grasps.pos_grasps
    rng = np.random.default_rng(0)
    samples = []
    for view, seen in enumerate((slice(None), slice(0, grasps.num_pos // 2), slice(0, 0))):
        pts = [rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.0], (200, 3)), g.points[seen]]
        seg = [np.full(200, -1), grasps.pos_object[seen]]
        cloud = label_view(np.concatenate(pts), np.concatenate(seg), grasps, 0.001)
        samples.append(
            SceneSample.from_arrays(
                scene_id="s00000007",
                view_index=view,
                seed=0,
                split="test",
                points_world=cloud.points_world,
                labels=cloud.labels,
                masks=cloud.masks,
                point_source=cloud.source,
                segment_id=cloud.segment,
                meta={
                    "object_names": ["a", "b"],
                    "T_world_obj": poses,
                    "T_world_cam": np.eye(4),
                    "intrinsics": {
                        "width": 64,
                        "height": 48,
                        "fx": 60.0,
                        "fy": 60.0,
                        "cx": 31.5,
                        "cy": 23.5,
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
        )
    builder = SceneBuilder(_DictObjectSet({o.name: o for o in objs}), GRIPPER)
    return samples, builder, grasps


class _Oracle:
    """Returns the scene's label grasps (confidence = their score label), optionally with
    junk grasps in free air at a given confidence; counts its calls."""

    name = "oracle"

    def __init__(self, samples, junk: int = 0, junk_confidence: float = 0.01) -> None:
        self.by_seed = {planner_input(s, RahpConfig()).seed: s for s in samples}
        self.junk, self.junk_confidence = junk, junk_confidence
        self.calls = 0
        self.inputs: list[PlannerInput] = []

    def __call__(self, observation: PlannerInput) -> GraspSet:
        self.calls += 1
        self.inputs.append(observation)
        g = self.by_seed[observation.seed].grasps
        conf = 0.5 + 0.5 * g["score"].astype(np.float64)
        points, approach, opening = g["points"], g["approach"], g["opening"]
        depth = g["depth"]
        if self.junk:
            air = np.tile([0.5, 0.5, 0.3], (self.junk, 1))
            points = np.vstack([points, air])
            approach = np.vstack([approach, np.tile([0.0, 0.0, 1.0], (self.junk, 1))])
            opening = np.vstack([opening, np.tile([1.0, 0.0, 0.0], (self.junk, 1))])
            depth = np.concatenate([depth, np.full(self.junk, 0.02)])
            conf = np.concatenate([conf, np.full(self.junk, self.junk_confidence)])
        return GraspSet.create(points, approach, opening, depth, 0.06, conf, category_prob=conf)


def test_the_oracle_finds_every_label_at_full_precision(dataset) -> None:
    samples, builder, grasps = dataset
    result = evaluate_rahp(_Oracle(samples), samples, builder, progress=False)
    assert grasps.num_pos > 10
    assert result.num_views == 3 and result.num_scenes == 1
    # visible labels only: all of view 0, half of view 1, none of view 2
    assert result.num_labels == grasps.num_pos + grasps.num_pos // 2
    assert result.rahp == pytest.approx(1.0)
    assert result.precision_at_rahp == pytest.approx(1.0)
    assert result.average_precision == pytest.approx(1.0)
    assert result.num_positive == result.num_predictions == 3 * grasps.num_pos
    assert result.threshold == pytest.approx(result.curve.thresholds[-1])
    assert result.outcome_counts()["positive"] == 3 * grasps.num_pos
    # counting every scene label in every view instead
    every = evaluate_rahp(_Oracle(samples), samples, builder, config=RahpConfig(labels="all"))
    assert every.num_labels == 3 * grasps.num_pos and every.rahp == pytest.approx(1.0)


def test_low_confidence_junk_does_not_change_rahp_but_confident_junk_does(dataset) -> None:
    samples, builder, grasps = dataset
    low = evaluate_rahp(_Oracle(samples, junk=5), samples, builder, progress=False)
    assert low.rahp == pytest.approx(1.0) and low.threshold > 0.01
    assert low.curve.precision[-1] < 1.0  # the junk is negative
    assert low.outcome_counts()["no_object"] == 15
    # one junk grasp per view above every label: precision stays below 99 %
    high = evaluate_rahp(_Oracle(samples, junk=1, junk_confidence=0.999), samples, builder)
    assert high.rahp == 0.0 and high.threshold is None
    loose = evaluate_rahp(
        _Oracle(samples, junk=1, junk_confidence=0.999),
        samples,
        builder,
        config=RahpConfig(target_precision=0.9),
    )
    assert loose.rahp == pytest.approx(1.0)


def test_the_planner_sees_only_the_observed_cloud(dataset) -> None:
    samples, builder, _ = dataset
    oracle = _Oracle(samples)
    evaluate_rahp(oracle, samples[:1], builder, max_views=1)
    s = samples[0]
    observed = np.isin(s.point_source, [PointSource.GROUND, PointSource.OBSERVED])
    assert np.any(~observed)  # the sample holds added label points
    assert len(oracle.inputs[0].points_scene) == int(observed.sum())
    np.testing.assert_allclose(oracle.inputs[0].T_scene_cam, np.eye(4))
    evaluate_rahp(oracle, samples[:1], builder, config=RahpConfig(input_points="all"))
    assert len(oracle.inputs[1].points_scene) == s.num_points


def test_records_resume_and_refuse_other_settings(dataset, tmp_path) -> None:
    samples, builder, _ = dataset
    path = tmp_path / "rahp.jsonl"
    first = _Oracle(samples, junk=2)
    a = evaluate_rahp(first, samples[:2], builder, records_path=path)
    assert first.calls == 2
    again = _Oracle(samples, junk=2)
    b = evaluate_rahp(again, samples, builder, records_path=path)
    assert again.calls == 1  # only the third view is new
    assert b.num_views == 3
    c = evaluate_rahp(_Oracle(samples, junk=2), samples, builder)
    assert b.rahp == c.rahp and b.average_precision == pytest.approx(c.average_precision)
    np.testing.assert_allclose(b.curve.precision, c.curve.precision)
    assert a.num_views == 2
    # a line cut off by a crash is run again
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1] + [lines[-1][:20]]) + "\n")
    third = _Oracle(samples, junk=2)
    evaluate_rahp(third, samples, builder, records_path=path)
    assert third.calls == 1
    with pytest.raises(EvaluationError, match="records of planner"):
        evaluate_rahp(
            _Oracle(samples),
            samples,
            builder,
            config=RahpConfig(position_tol_m=0.02),
            records_path=path,
        )
    with pytest.raises(EvaluationError, match="GripperSpec"):
        evaluate_rahp(_Oracle(samples), samples, builder, RahpConfig())


def test_records_cut_by_a_kill_resume_exactly(dataset, tmp_path) -> None:
    samples, builder, _ = dataset
    path = tmp_path / "rahp.jsonl"
    whole = evaluate_rahp(_Oracle(samples, junk=2), samples, builder, records_path=path)
    # kill -9 while writing the last record: the line has no newline
    data = path.read_bytes()
    path.write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 30])
    first = _Oracle(samples, junk=2)
    resumed = evaluate_rahp(first, samples, builder, records_path=path)
    assert first.calls == 1 and resumed.rahp == whole.rahp
    # the re-run view's record is whole, not glued to the cut line: nothing to do next time
    second = _Oracle(samples, junk=2)
    evaluate_rahp(second, samples, builder, records_path=path)
    assert second.calls == 0
    # killed while writing the header: the file starts over
    path.write_bytes(path.read_bytes()[:10])
    third = _Oracle(samples, junk=2)
    assert evaluate_rahp(third, samples, builder, records_path=path).num_views == 3
    assert third.calls == 3


def test_a_failing_planner_costs_its_views_only(dataset) -> None:
    samples, builder, _ = dataset

    def broken(observation: PlannerInput) -> GraspSet:
        raise RuntimeError("no grasps today")

    result = evaluate_rahp(broken, samples, builder, name="broken")
    assert result.num_views == 3 and result.num_predictions == 0
    assert all(r.error == "RuntimeError: no grasps today" for r in result.records)
    assert result.rahp == 0.0
    assert result.to_json()["failed_views"] == [["s00000007", v] for v in range(3)]


def test_json_and_figure(dataset, tmp_path) -> None:
    samples, builder, _ = dataset
    result = evaluate_rahp(_Oracle(samples, junk=3), samples, builder)
    data = json.loads(json.dumps(result.to_json(curve_points=3), allow_nan=False))
    assert data["metrics"]["rahp"] == pytest.approx(1.0)
    assert data["metrics"]["num_views"] == 3
    assert len(data["curve"]["thresholds"]) == 3
    assert data["views"][2]["num_labels"] == 0
    assert set(result.metrics()) >= {"rahp", "rahp_threshold", "average_precision"}
    path = plot_pr_curves({"oracle": result}, tmp_path / "pr.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_config_validation(dataset) -> None:
    for bad in (
        {"position_tol_m": 0.0},
        {"approach_tol_deg": 0.0},
        {"opening_tol_deg": 200.0},
        {"target_precision": 1.5},
        {"labels": "some"},
        {"input_points": "depth"},
        {"max_grasps": 0},
    ):
        with pytest.raises(EvaluationError):
            RahpConfig(**bad)
    samples, _, _ = dataset
    with pytest.raises(EvaluationError, match="gripper"):
        evaluate_rahp(_Oracle(samples), samples, _DictObjectSet({}))
