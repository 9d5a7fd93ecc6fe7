"""The agreement study: simulated trials from one settled state, records of both judges, the
confusion counts and RAHP-style numbers per judge, offline rechecks, and Fig. 6's levels."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from graspnet2.data.synthetic import random_scene_sample
from graspnet2.eval.agreement import judge_curves, recheck, study_view
from graspnet2.eval.agreement_summary import agreement_metrics, confusion, summarise
from graspnet2.eval.judges.analytic import GraspCheckConfig
from graspnet2.eval.rahp import LEVELS, levels_table, rows_from_agreement
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.sim.trial import SceneTrials, TrialConfig
from graspnet2.vis.plots import plot_levels

GRIPPER = GripperSpec()
BOX = (0.03, 0.05, 0.04)


def _box_scene():
    box = ObjectMesh("box", trimesh.creation.box(extents=BOX))
    T = np.eye(4)
    T[2, 3] = 0.5 * BOX[2]
    return [box], T[None]


def _top_down(x: float, y: float, depth: float, top: float = BOX[2]) -> GraspSet:
    """A top-down grasp at (x, y) on a surface at height ``top``, opening along world x."""
    return GraspSet.create(
        points=[[x, y, top]],
        approach=[[0.0, 0.0, 1.0]],
        opening=[[1.0, 0.0, 0.0]],
        depth=depth,
        width=0.03,
        score=[0.9],
    )


def test_every_trial_starts_from_the_same_settled_scene() -> None:
    objects, T = _box_scene()
    grasp = _top_down(0.0, 0.0, 0.02).poses[0]
    with SceneTrials(objects, T, GRIPPER, TrialConfig()) as trials:
        assert not trials.moved(0.005).any()
        first = trials.execute(grasp)
        second = trials.execute(grasp)  # the box was carried away by the first: restored
        air = trials.execute(_top_down(0.3, 0.0, 0.02).poses[0])
        assert trials.masses_kg[0] == pytest.approx(500 * np.prod(BOX))
    assert first.success and first.held_object == 0
    assert second.success and second.held_object == 0
    assert not air.success and air.held_object is None


class TwoGrasps:
    """Planner stand-in: a good top-down grasp of the box and one in the air beside it."""

    def __call__(self, observation):
        good = _top_down(0.0, 0.0, 0.02)
        air = _top_down(0.2, 0.0, 0.02, top=0.05)
        return GraspSet(
            *(
                np.concatenate([getattr(good, f), getattr(air, f)])
                for f in ("poses", "points", "approach", "opening", "depth", "width", "score")
            ),
            category_prob=np.array([0.9, 0.4]),
        )


def _sample_of_the_box():
    sample = random_scene_sample(np.random.default_rng(0), num_objects=1, num_grasps=4)
    _, T = _box_scene()
    sample.meta["T_world_obj"] = T
    # one label grasp: the good grasp's (p, n, r) on object 0, seen by the camera
    p = np.array([[0.0, 0.0, BOX[2]]], np.float32)
    sample.grasps.update(
        points=p,
        approach=np.array([[0, 0, 1]], np.float32),
        opening=np.array([[1, 0, 0]], np.float32),
        object_index=np.array([0], np.int32),
        depth=np.array([0.02], np.float32),
        width=np.array([0.03], np.float32),
        q_c=np.array([0.1], np.float32),
        score=np.array([1.0], np.float32),
    )
    # the camera saw the label's grasp point (an observed point on it)
    observed = np.flatnonzero(sample.point_source == 1)[0]
    sample.points_world[observed] = p[0]
    return sample


def _study(top_k=5):
    objects, _ = _box_scene()
    sample = _sample_of_the_box()

    def trials(objs, T):
        return SceneTrials(objs, T, GRIPPER, TrialConfig())

    return study_view(
        sample,
        {"two": TwoGrasps()},
        objects,
        GRIPPER,
        GraspCheckConfig(),
        trials,
        top_k=top_k,
    ), sample


def test_study_view_records_both_judges_and_the_label_matches(tmp_path) -> None:
    view, sample = _study()
    records = view["records"]
    assert [r["rank"] for r in records] == [0, 1]
    good, air = records
    assert good["sim"]["success"] and not air["sim"]["success"]
    assert air["check"]["labels"] == "no_object" and air["object_index"] == -1
    assert good["object_mass_kg"] == pytest.approx(500 * np.prod(BOX))
    assert np.asarray(good["T_world_grasp"]).shape == (4, 4)
    assert {"labels", "sim", "mu_sim", "pad_3mm"} <= set(view["label_confidence"]["two"])
    counts = confusion(records, "labels")
    assert sum(counts.values()) == 2 and counts["check-sim-"] >= 1
    m = agreement_metrics(counts)
    assert m["n"] == 2 and 0 <= m["accuracy"] <= 1
    summary = summarise(records)
    assert summary["planners"]["two"]["sim_success"] == 0.5
    # the simulated judge finds the view's label (the lifted box, within the tolerances)
    views = [{"scene_id": sample.scene_id, "view_index": 0, **view}]
    curves = judge_curves(views)
    assert view["num_labels"] == 1
    sim = curves["two"]["sim"]
    assert sim["positive"] == 1 and sim["recall_at_p99"] == 1.0
    # top-1 only: one record
    one, _ = _study(top_k=1)
    assert len(one["records"]) == 1
    # rechecking from the stored poses gives the same verdicts
    stale = json.loads(json.dumps(view))
    stale["records"][0]["check"]["retired_variant"] = "positive"
    stale["label_confidence"]["two"]["retired_variant"] = [1.0]
    again = recheck(stale, _box_scene()[0], GRIPPER, GraspCheckConfig())
    assert [r["check"] for r in again["records"]] == [r["check"] for r in records]
    assert "retired_variant" not in again["label_confidence"]["two"]
    assert again["label_confidence"]["two"]["sim"] == view["label_confidence"]["two"]["sim"]
    assert again["label_confidence"]["two"]["labels"] == view["label_confidence"]["two"]["labels"]
    # Fig. 6 levels from a study directory
    study = tmp_path / "study"
    study.mkdir()
    (study / "records.jsonl").write_text(
        json.dumps({"format": "x"})
        + "\n"
        + json.dumps({**views[0], "object_names": ["box"]})
        + "\n"
    )
    rows = rows_from_agreement([study])
    assert {r.judge for r in rows} >= {"labels", "sim"}
    assert "| two | sim |" in levels_table(rows)
    assert plot_levels(
        [r for r in rows if r.judge in ("labels", "sim")], tmp_path / "f.png", LEVELS
    ).is_file()


class _BoxSet:
    """Object-set stand-in: every name loads the test box."""

    def load(self, name: str) -> ObjectMesh:
        return _box_scene()[0][0]


def test_rahp_judged_by_simulated_execution(tmp_path) -> None:
    """evaluate.py's rahp.judge=sim: the grasps are executed (the box lifted, the air grasp
    not), the label is found by the lifted grasp, and at most rahp.sim.max_grasps are judged."""
    from omegaconf import OmegaConf

    from graspnet2.eval.judges.analytic import Outcome
    from graspnet2.eval.judges.scenes import SceneBuilder
    from graspnet2.eval.judges.simulated import SimulatedCheck
    from graspnet2.eval.rahp import RahpConfig, evaluate_rahp
    from graspnet2.pipelines.config import ConfigError
    from graspnet2.pipelines.rahp_data import rahp_judge

    sample = _sample_of_the_box()
    sample.meta["object_names"] = ["box"]
    builder = SceneBuilder(_BoxSet(), GRIPPER, GraspCheckConfig())
    rcfg = OmegaConf.create({"judge": "sim", "check": {}, "sim": {"max_grasps": 10, "trial": {}}})
    judge, config, stem = rahp_judge(rcfg, builder, RahpConfig(), "boxes")
    assert isinstance(judge, SimulatedCheck) and config.max_grasps == 10 and stem == "boxes-sim"
    executed = []
    execute = SceneTrials.execute

    def spy(self, T):
        executed.append(np.asarray(T))
        return execute(self, T)

    SceneTrials.execute = spy  # type: ignore[method-assign]
    try:
        with judge:
            result = evaluate_rahp(
                TwoGrasps(), [sample], builder, config=config, progress=False, judge=judge,
                records_path=tmp_path / f"{stem}.jsonl",
            )  # fmt: skip
            assert len(executed) == 2  # both grasps were executed in the simulator
            # one grasp per view under rahp.sim.max_grasps=1: only the most confident runs
            _, one, _ = rahp_judge(
                OmegaConf.merge(rcfg, {"sim": {"max_grasps": 1}}), builder, RahpConfig(), "b"
            )
            single = evaluate_rahp(
                TwoGrasps(), [sample], builder, config=one, progress=False, judge=judge
            )
    finally:
        SceneTrials.execute = execute  # type: ignore[method-assign]
    record = result.records[0]
    assert record.outcome.tolist() == [Outcome.POSITIVE, Outcome.NO_OBJECT]
    assert record.label_confidence.tolist() == [pytest.approx(0.9)]  # found by the lift
    assert result.rahp == 1.0 and result.precision_at_rahp == 1.0
    assert len(executed) == 3 and single.records[0].outcome.tolist() == [Outcome.POSITIVE]
    assert (tmp_path / "boxes-sim.jsonl").is_file()
    # the analytic judge stays the default, with its own records file
    none, _, analytic_stem = rahp_judge(OmegaConf.create({"check": {}}), builder, RahpConfig(), "b")
    assert none is None and analytic_stem == "b"
    with pytest.raises(ConfigError, match="rahp.judge"):
        rahp_judge(OmegaConf.create({"judge": "simulation"}), builder, RahpConfig(), "b")
    with pytest.raises(ConfigError, match="max_grasps"):
        rahp_judge(OmegaConf.merge(rcfg, {"sim": {"max_grasps": 0}}), builder, RahpConfig(), "b")


def test_simulated_failures_keep_their_reason() -> None:
    from graspnet2.eval.judges.analytic import Outcome
    from graspnet2.eval.judges.simulated import outcomes_as_check
    from graspnet2.sim.gripper import GraspOutcome

    check = outcomes_as_check(
        [
            GraspOutcome(True, "success", held_body=3, held_object=1),
            GraspOutcome(False, "collision at pre-grasp"),
            GraspOutcome(False, "object not lifted"),
            GraspOutcome(False, "nothing held"),
        ]
    )
    assert check.outcome.tolist() == [
        Outcome.POSITIVE, Outcome.COLLISION, Outcome.NO_FORCE_CLOSURE, Outcome.NO_OBJECT,
    ]  # fmt: skip
    assert check.object_index.tolist() == [1, -1, -1, -1]
    assert check.positive.tolist() == [True, False, False, False]
    assert check.collides.tolist() == [False, True, False, False]


def test_agreement_figure_pools_studies_and_names_each_source() -> None:
    from graspnet2.eval.agreement_summary import agreement_figure

    def rec(planner, check, lifted):
        return {"planner": planner, "check": {"c": check}, "sim": {"success": lifted}}

    studies = {
        "a": [rec("p", "positive", True), rec("p", "collision", False)],
        "b": [rec("label_candidates", "positive", False), rec("p", "positive", True)],
    }
    fig = agreement_figure("c", studies)
    assert fig["check"] == "c" and fig["grasps"] == 4
    assert fig["confusion"] == {"check+sim+": 2, "check+sim-": 1, "check-sim+": 0, "check-sim-": 1}
    assert fig["precision"] == pytest.approx(2 / 3) and fig["recall"] == 1.0
    assert fig["kappa"] == pytest.approx(0.5)
    assert fig["studies"]["a"]["kappa"] == 1.0 and fig["studies"]["b"]["grasps"] == 2
    assert fig["sources"]["label_candidates"]["precision"] == 0.0
    with pytest.raises(ValueError, match="recheck"):
        agreement_figure("other", studies)


def test_a_study_takes_the_planners_first_grasps_in_its_own_order() -> None:
    from graspnet2.eval.agreement import top_grasps

    class Ranked:  # a planner's set: ordered by its own key, not by category_prob
        category_prob = np.array([0.2, 0.9, 0.5, 0.7])

        def __len__(self) -> int:
            return 4

    assert top_grasps(Ranked(), 2).tolist() == [0, 1]
    assert top_grasps(Ranked(), None).tolist() == [0, 1, 2, 3]
