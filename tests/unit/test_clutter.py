"""Tests for the clutter world (sim.clutter_world) and clutter removal (eval.clutter)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.baselines.highest_point import HighestPointPlanner
from graspnet2.eval import EvaluationError, PlannerInput
from graspnet2.eval.clutter import (
    AttemptRecord,
    ClutterProtocol,
    RoundRecord,
    round_path,
    run_clutter,
    run_round,
    summarize,
)
from graspnet2.eval.clutter.protocol import (
    END_CLEARED,
    END_CONSECUTIVE_FAILURES,
    END_MAX_ATTEMPTS,
    END_NO_GRASPS,
    NO_GRASPS,
)
from graspnet2.eval.clutter.summary import stopped_by
from graspnet2.geometry import GripperSpec
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.objects import MeshFolderConfig, MeshFolderObjectSet, ObjectMesh
from graspnet2.sim import SimConfigError
from graspnet2.sim.clutter_world import ClutterWorld, ClutterWorldConfig

YCB = Path("/work/shared/ycb")
#: A small camera keeps the embree renders of the tests cheap.
SMALL_CAMERA = CameraIntrinsics.from_fov(160, 120)
WORLD = ClutterWorldConfig(intrinsics=SMALL_CAMERA)


def _pool() -> list[ObjectMesh]:
    return [
        ObjectMesh("box_a", trimesh.creation.box(extents=(0.04, 0.03, 0.05))),
        ObjectMesh("box_b", trimesh.creation.box(extents=(0.035, 0.035, 0.035))),
        ObjectMesh("cylinder", trimesh.creation.cylinder(radius=0.018, height=0.06)),
    ]


def _protocol(**changes) -> ClutterProtocol:
    base = ClutterProtocol("test", 2, "pile", max_attempts=3, rounds=1, seeds=(0,))
    return dataclasses.replace(base, **changes)


def _air_grasp() -> GraspSet:
    """One top-down grasp far outside the tote: always "missed"."""
    return GraspSet.create(
        points=[[0.5, 0.5, 0.1]], approach=[[0, 0, 1]], opening=[[1, 0, 0]], depth=0.02,
        width=0.04, score=[1.0],
    )  # fmt: skip


class Scripted:
    """Returns a fixed answer (or raises) and counts its calls."""

    name = "scripted"

    def __init__(self, answer) -> None:
        self.answer = answer
        self.calls = 0

    def __call__(self, observation: PlannerInput) -> GraspSet:
        self.calls += 1
        assert observation.points_scene.shape[1] == 3
        assert observation.T_scene_cam is not None and observation.depth_m is not None
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer


# ------------------------------------------------------------------------------- the world
def test_world_config_validation():
    with pytest.raises(SimConfigError, match="unknown clutter scene"):
        ClutterWorldConfig(scene="heap")
    with pytest.raises(SimConfigError, match="min <= max"):
        ClutterWorldConfig(camera_distance_range_m=(0.8, 0.5))


def test_pile_world_is_deterministic_and_observed():
    poses = []
    for _ in range(2):
        with ClutterWorld(_pool(), GripperSpec(), WORLD, np.random.default_rng(3)) as world:
            assert world.remaining == [0, 1, 2] and world.num_placed == 3
            poses.append(np.stack([world.T_world_obj(k) for k in world.remaining]))
            obs = world.observe()
            half = 0.5 * WORLD.drop.tote_size_m
            assert np.all(np.abs(obs.points_world[:, :2]) <= half + 1e-6)
            assert set(np.unique(obs.segment)) <= {-1, 0, 1, 2}
            world.remove(1)
            assert world.remaining == [0, 2]
            obs = world.observe()
            assert 1 not in set(np.unique(obs.segment))
            with pytest.raises(SimConfigError, match="not in the world"):
                world.remove(1)
    np.testing.assert_allclose(poses[0], poses[1])
    assert np.all(poses[0][:, 2, 3] > 0) and np.all(poses[0][:, 2, 3] < 0.12)


def test_packed_world_stands_objects_upright_apart():
    config = dataclasses.replace(WORLD, scene="packed")
    with ClutterWorld(_pool(), GripperSpec(), config, np.random.default_rng(1)) as world:
        assert world.num_placed + len(world.lost_during("setup")) == 3
        assert world.num_placed >= 2
        for k in world.remaining:
            T = world.T_world_obj(k)
            assert T[:3, 2] @ np.array([0.0, 0.0, 1.0]) > 0.99  # object z still up
        bodies = [world.body(k) for k in world.remaining]
        for i, a in enumerate(bodies):
            for b in bodies[i + 1 :]:
                points = world.client.getClosestPoints(a, b, distance=0.0)
                assert all(p[8] > -1e-3 for p in points)


def _box_world(extents: tuple[float, float, float]) -> ClutterWorld:
    """A packed world of one standing box."""
    box = [ObjectMesh("box", trimesh.creation.box(extents=extents))]
    config = dataclasses.replace(WORLD, scene="packed")
    return ClutterWorld(box, GripperSpec(), config, np.random.default_rng(0))


def _top_down(T_world_obj: np.ndarray) -> np.ndarray:
    """A top-down grasp frame at an upright object's centre, opening along one of its faces."""
    T = np.eye(4)
    T[:3, :3] = T_world_obj[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = T_world_obj[:3, 3]
    return T


def test_held_object_is_removed_by_execute_grasp():
    """A single box grasped at its top centre: success, removed, the world is empty."""
    with _box_world((0.04, 0.04, 0.04)) as world:
        outcome = world.execute_grasp(_top_down(world.T_world_obj(0)))  # tips 2 cm below the top
        assert outcome.success, outcome
        assert outcome.held_object == 0
        assert world.remaining == []


def test_execute_grasp_names_what_stopped_the_approach():
    """A finger landing on the box's top is stopped by object 0; tips aimed below the ground
    far from it, by the ground (-1); a clear approach touches nothing."""
    with _box_world((0.04, 0.04, 0.04)) as world:
        T_world_obj = world.T_world_obj(0)
        T = _top_down(T_world_obj)
        away = T_world_obj[:3, 3] - 0.07 * np.sign(T_world_obj[:2, 3] @ [1, 1]) * np.array(
            [1.0, 1.0, 0.0]
        )  # towards the tote centre, clear of the box
        T[:3, 3] = [away[0], away[1], -0.01]
        ground = world.execute_grasp(T)
        assert ground.approach_fraction < 1.0 and ground.approach_objects == (-1,), ground
        # the -x finger (centred max_opening / 2 + thickness / 2 = 34 mm from the grasp
        # centre) straight above the box centre, the tips aimed 2 cm below its top
        T[:3, 3] = world.T_world_obj(0)[:3, 3] + 0.034 * T[:3, 0]
        top = world.execute_grasp(T)
        assert top.approach_fraction < 1.0 and top.approach_objects == (0,), top
        # a finger met the top face, 2 cm above where the tips were sent
        assert top.approach_touch_part == "finger"
        assert top.approach_touch_above_tips_m == pytest.approx(0.02, abs=0.003)
        assert ground.approach_touch_above_tips_m == pytest.approx(0.01, abs=0.003)
        T[:3, 3] = [away[0], away[1], 0.05]  # mid-air: nothing on the way
        air = world.execute_grasp(T)
        assert air.approach_objects == () and air.approach_touch_part is None


def test_palm_meeting_a_tall_object_is_told_apart():
    """Fingers straddle a 3 cm box 10 cm tall, the tips sent to its middle: the palm (45 mm
    above the tips) lands on its top first, 5 cm above where the tips were sent."""
    with _box_world((0.03, 0.03, 0.10)) as world:
        outcome = world.execute_grasp(_top_down(world.T_world_obj(0)))
    assert outcome.approach_objects == (0,) and outcome.approach_touch_part == "palm", outcome
    assert outcome.approach_touch_above_tips_m == pytest.approx(0.05, abs=0.004)


class FingerOnTop(Scripted):
    """One top-down grasp whose -x finger lands on the highest object point, tips 2 cm below."""

    def __init__(self) -> None:
        super().__init__(None)

    def __call__(self, observation: PlannerInput) -> GraspSet:
        self.calls += 1
        top = observation.points_scene[np.argmax(observation.points_scene[:, 2])]
        return GraspSet.create(
            points=[top + [0.034, 0.0, 0.0]], approach=[[0, 0, 1]], opening=[[1, 0, 0]],
            depth=0.02, width=0.06, score=[1.0],
        )  # fmt: skip


def test_round_records_say_what_stopped_the_approach():
    record = run_round(FingerOnTop(), _pool(), _protocol(max_attempts=1), 0, 0, world_config=WORLD)
    a = record.attempts[0]
    assert a.approach_fraction is not None and a.approach_fraction < 1.0
    assert a.approach_touched and all(0 <= k < 2 for k in a.approach_touched), a
    assert a.touch_part == "finger" and a.depth_m == pytest.approx(0.02)
    assert a.touch_above_tips_m is not None and 0.005 < a.touch_above_tips_m < 0.03


@pytest.mark.skipif(not (YCB / "meshes").is_dir(), reason="no YCB copy at /work/shared/ycb")
def test_ycb_packed_world_builds_and_renders():
    object_set = MeshFolderObjectSet(MeshFolderConfig(root=str(YCB)))
    names = [n for n in object_set.names() if n.startswith(("005_", "009_"))]
    objects = [object_set.load(n) for n in names]
    config = dataclasses.replace(WORLD, scene="packed")
    with ClutterWorld(objects, GripperSpec(), config, np.random.default_rng(0)) as world:
        assert world.num_placed >= 1
        assert len(world.observe()) > 0


# ------------------------------------------------------------------------------- protocols
def _preset(name: str) -> ClutterProtocol:
    """The protocol of conf/clutter/protocol/NAME.yaml."""
    from graspnet2.pipelines.evaluate import clutter_protocol

    return clutter_protocol(name)


def test_presets_follow_the_paper_and_vgn():
    paper, pile, packed = _preset("paper"), _preset("vgn_pile"), _preset("vgn_packed")
    assert (paper.num_objects, paper.max_attempts, paper.rounds, paper.scene) == (6, 10, 20, "pile")
    assert not paper.end_on_no_grasps
    for p, scene in ((pile, "pile"), (packed, "packed")):
        assert (p.num_objects, p.max_consecutive_failures, p.rounds, p.scene) == (5, 2, 100, scene)
        assert p.end_on_no_grasps and p.max_attempts is None and len(p.seeds) > 1


def test_protocol_validation():
    with pytest.raises(EvaluationError, match="never end"):
        ClutterProtocol("x", 3)
    with pytest.raises(EvaluationError, match="scene"):
        ClutterProtocol("x", 3, "heap", max_attempts=2)
    with pytest.raises(EvaluationError, match="distinct"):
        ClutterProtocol("x", 3, max_attempts=2, seeds=(1, 1))


def test_failing_planner_uses_up_max_attempts():
    planner = Scripted(_air_grasp())
    record = run_round(planner, _pool(), _protocol(), 0, 0, world_config=WORLD)
    assert record.end_reason == END_MAX_ATTEMPTS
    assert planner.calls == 3 and record.num_attempts == 3 and record.successes == 0
    assert all(a.reason == "missed" and a.executed for a in record.attempts)
    # in the air: the whole approach, nothing touched, the planned depth recorded
    assert all(a.approach_fraction == 1.0 and a.approach_touched == [] for a in record.attempts)
    assert all(a.depth_m == pytest.approx(0.02) for a in record.attempts)
    assert all(a.touch_part is None and a.touch_above_tips_m is None for a in record.attempts)
    assert record.removed == 0 and record.objects == 2


def test_vgn_rules_end_after_two_consecutive_failures():
    planner = Scripted(_air_grasp())
    protocol = _preset("vgn_pile").replace(num_objects=2, rounds=1, seeds=(0,))
    record = run_round(planner, _pool(), protocol, 0, 0, world_config=WORLD)
    assert record.end_reason == END_CONSECUTIVE_FAILURES
    assert planner.calls == 2 and record.num_attempts == 2


def test_no_grasps_ends_a_vgn_round_but_costs_a_paper_attempt():
    protocol = _preset("vgn_packed").replace(num_objects=1, rounds=1, seeds=(0,))
    vgn = run_round(Scripted(GraspSet.empty()), _pool(), protocol, 0, 0, world_config=WORLD)
    assert vgn.end_reason == END_NO_GRASPS
    assert vgn.num_attempts == 0 and len(vgn.attempts) == 1
    assert not vgn.attempts[0].counted
    paper = run_round(Scripted(GraspSet.empty()), _pool(), _protocol(), 0, 0, world_config=WORLD)
    assert paper.end_reason == END_MAX_ATTEMPTS and paper.num_attempts == 3
    assert all(a.reason == NO_GRASPS and not a.executed for a in paper.attempts)


def test_raising_planner_costs_attempts_and_the_round_completes(tmp_path):
    planner = Scripted(RuntimeError("boom"))
    summary = run_clutter(lambda: planner, _pool(), _protocol(), tmp_path, progress=False)
    record = RoundRecord.load(round_path(tmp_path, 0, 0))
    assert record.end_reason == END_MAX_ATTEMPTS and record.num_attempts == 3
    assert all(a.reason.startswith("planner error: RuntimeError: boom") for a in record.attempts)
    assert summary.attempts == 3 and summary.success_rate == 0.0


def test_highest_point_planner_clears_a_single_box():
    pool = [ObjectMesh("box", trimesh.creation.box(extents=(0.04, 0.04, 0.04)))]
    protocol = _protocol(num_objects=1)
    record = run_round(HighestPointPlanner(), pool, protocol, 0, 0, world_config=WORLD)
    assert record.end_reason == END_CLEARED
    assert record.removed == 1 and record.successes == 1
    assert record.attempts[0].held_object == 0


def test_resume_skips_finished_rounds(tmp_path):
    calls = {"factory": 0}
    planner = Scripted(_air_grasp())

    def factory():
        calls["factory"] += 1
        return planner

    protocol = _protocol(num_objects=1, max_attempts=1, rounds=2)
    first = run_clutter(factory, _pool(), protocol, tmp_path, progress=False)
    assert planner.calls == 2 and first.rounds == 2
    assert round_path(tmp_path, 0, 1).is_file() and (tmp_path / "summary.json").is_file()
    round_path(tmp_path, 0, 1).unlink()  # as if interrupted before round 1 was written
    run_clutter(factory, _pool(), protocol, tmp_path, progress=False)
    assert planner.calls == 3  # only round 1 ran again
    again = run_clutter(factory, _pool(), protocol, tmp_path, progress=False)
    assert planner.calls == 3 and calls["factory"] == 2  # nothing left: no planner built
    assert again.to_dict() == json.loads((tmp_path / "summary.json").read_text())
    with pytest.raises(EvaluationError, match="another out_dir"):
        run_clutter(factory, _pool(), protocol.replace(max_attempts=5), tmp_path, progress=False)


# ------------------------------------------------------------------------------- summary
def _record(seed: int, objects: int, outcomes: list[bool], planner_s: float = 0.1) -> RoundRecord:
    attempts = [AttemptRecord(planner_s, 1, True, ok, "success" if ok else "x") for ok in outcomes]
    return RoundRecord(
        protocol={"name": "t"}, planner="p", seed=seed, round=0, object_names=[], objects=objects,
        removed=sum(outcomes), lost_setup=[], fell_out=[], attempts=attempts, end_reason="e",
        wall_seconds=1.0, physics_steps=0,
    )  # fmt: skip


def test_summary_arithmetic():
    records = [
        _record(0, 4, [True, False, True, True]),  # 3/4 attempts, 3/4 removed
        _record(0, 2, [False, False]),  # 0/2, 0/2
        _record(1, 5, [True] * 5, planner_s=0.3),  # 5/5, 5/5
    ]
    s = summarize(records)
    assert (s.rounds, s.attempts, s.successes, s.objects, s.removed) == (3, 11, 8, 11, 8)
    assert s.success_rate == pytest.approx(8 / 11)
    assert s.completion_rate == pytest.approx(8 / 11)
    assert s.completion_rate_round_mean == pytest.approx((0.75 + 0.0 + 1.0) / 3)
    assert s.per_seed[0]["success_rate"] == pytest.approx(3 / 6)
    assert s.per_seed[1]["completion_rate"] == pytest.approx(1.0)
    assert s.success_rate_mean == pytest.approx(0.75)
    assert s.success_rate_std == pytest.approx(np.std([0.5, 1.0], ddof=1))
    assert s.planner_seconds_mean == pytest.approx((6 * 0.1 + 5 * 0.3) / 11)
    assert s.attempt_reasons == {"success": 8, "x": 3} and s.stopped_short == 0
    empty = summarize([_record(0, 3, [])])
    assert np.isnan(empty.success_rate) and empty.to_dict()["success_rate"] is None


def test_summary_counts_outcomes_and_short_approaches():
    """Where a planner loses its grasps: each counted attempt's outcome, and those whose
    fingers met something before their planned depth (an uncounted attempt is neither)."""

    def attempt(
        reason: str, fraction: float | None, counted: bool = True, touched: list[int] | None = None
    ) -> AttemptRecord:
        ok = reason == "success"
        return AttemptRecord(
            0.1, 1, counted, ok, reason, approach_fraction=fraction, approach_touched=touched
        )

    record = dataclasses.replace(
        _record(0, 4, []),
        attempts=[
            attempt("success", 1.0, touched=[]),
            attempt("success", 0.6, touched=[2]),  # short, yet held
            attempt("missed", 0.45),  # a record from before approach_touched
            attempt("missed", 1.0),
            attempt("no grasps", None),
            attempt("collision at pre-grasp", 0.0),  # blocked before it moved: not short
            attempt("planner error: ValueError: bad cloud", None),
            attempt("missed", 0.3, counted=False),
        ],
    )
    s = summarize([record])
    assert s.attempt_reasons == {
        "success": 2,
        "missed": 2,
        "no grasps": 1,
        "collision at pre-grasp": 1,
        "planner error": 1,
    }
    assert s.stopped_short == 2
    assert s.stopped_short_by == {"object": 1, "unrecorded": 1}
    assert s.to_dict()["attempt_reasons"]["missed"] == 2
    assert stopped_by(attempt("missed", 0.4, touched=[-1])) == "ground"
    assert stopped_by(attempt("missed", 0.4, touched=[-1, 3])) == "ground and object"
    from graspnet2.pipelines.evaluate_report import markdown_report

    report = markdown_report("p", None, {"protocol": {"name": "t"}, "sets": {"novel": s.to_dict()}})
    assert "2 stopped short of their planned depth (1 on an object, 1 not recorded)" in report


@pytest.mark.slow
def test_parallel_workers_match_in_process(tmp_path):
    import functools

    protocol = _protocol(num_objects=1, max_attempts=2, rounds=2)
    factory = functools.partial(HighestPointPlanner)
    serial = run_clutter(factory, _pool(), protocol, tmp_path / "a", progress=False)
    parallel = run_clutter(factory, _pool(), protocol, tmp_path / "b", workers=2, progress=False)
    for r in range(2):
        a = RoundRecord.load(round_path(tmp_path / "a", 0, r))
        b = RoundRecord.load(round_path(tmp_path / "b", 0, r))
        assert [x.reason for x in a.attempts] == [x.reason for x in b.attempts]
    assert serial.success_rate == parallel.success_rate


class _Interrupted(BaseException):
    """Stands in for Ctrl-C / SIGTERM: not an Exception, so call_planner does not catch it."""


def test_an_interrupted_vgn_run_resumes_without_redoing_finished_rounds(tmp_path):
    """VGN pile rules, 2 seeds x 2 rounds: the run is stopped inside its third round; the same
    call again plays only the rounds without a file, and the summary has all four."""
    protocol = _preset("vgn_pile").replace(num_objects=1, rounds=2, seeds=(0, 1))
    calls: list[int] = []

    class Planner(Scripted):
        def __init__(self, stop_at: int | None) -> None:
            super().__init__(_air_grasp())  # fails: every round ends after 2 failures
            self.stop_at = stop_at

        def __call__(self, observation):
            calls.append(1)
            if self.stop_at is not None and len(calls) == self.stop_at:
                raise _Interrupted
            return super().__call__(observation)

    with pytest.raises(_Interrupted):  # 2 calls per round: call 6 is inside the third round
        run_clutter(lambda: Planner(6), _pool(), protocol, tmp_path, world_config=WORLD,
                    progress=False)  # fmt: skip
    finished = sorted((tmp_path / "rounds").glob("*.json"))
    # round-major order: round 0 of both seeds first, so the stopped run covers both seeds
    assert [p.name for p in finished] == ["seed0000_round0000.json", "seed0001_round0000.json"]
    stamps = [p.stat().st_mtime_ns for p in finished]
    calls.clear()
    summary = run_clutter(lambda: Planner(None), _pool(), protocol, tmp_path, world_config=WORLD,
                          progress=False)  # fmt: skip
    assert len(calls) == 4  # two rounds of two failed attempts: only the unfinished rounds ran
    assert [p.stat().st_mtime_ns for p in finished] == stamps
    assert summary.rounds == 4 and summary.attempts == 8 and summary.successes == 0
    for seed in (0, 1):
        for r in (0, 1):
            record = RoundRecord.load(round_path(tmp_path, seed, r))
            assert record.end_reason == END_CONSECUTIVE_FAILURES and record.num_attempts == 2
