"""evaluate.py end to end: RAHP on a generated test split and clutter removal, resume, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh
from hydra import compose, initialize_config_dir

from graspnet2.pipelines.config import ConfigError, to_container
from graspnet2.pipelines.datagen import run as datagen
from graspnet2.pipelines.evaluate import clutter_protocol, run
from graspnet2.pipelines.paths import CONFIG_DIR
from tests.overrides import SMALL_CAMERA

FAST_DATAGEN = [
    "labelling.num_points=60",
    "labelling.num_rotations=12",
    "num_workers=1",
    "rrd_objects=0",
    "rrd_samples=0",
    "camera.cameras_per_scene=2",
    "scene.drop.max_objects=3",
    # the cost of a scene is its labels: cap the transfer's checks, render 320 x 240
    "scene.transfer.max_checks_per_view=60",
    *SMALL_CAMERA,
]


def _compose(name: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("meshes")
    (root / "meshes").mkdir()
    trimesh.creation.box(extents=(0.03, 0.05, 0.08)).export(root / "meshes" / "box.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.09).export(root / "meshes" / "can.obj")
    trimesh.creation.box(extents=(0.025, 0.04, 0.04)).export(root / "meshes" / "cube.obj")
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, meshes: Path) -> Path:
    out = tmp_path_factory.mktemp("gen")
    common = [f"paths.output_dir={out}", "objects=mesh_folder", f"objects.root={meshes}"]
    datagen(_compose("datagen", [*common, *FAST_DATAGEN, "stage=objects"]))
    # two scenes, both in the test split: the 4 views that the RAHP runs below evaluate
    test_only = ["stage=scenes", "num_scenes=2", "scene.split_fractions=[0.0,0.0,1.0]"]
    datagen(_compose("datagen", [*common, *FAST_DATAGEN, *test_only]))
    return out / "quickstart" / "dataset"


def _evaluate(out: Path, *overrides: str):
    return _compose(
        "evaluate",
        [f"out={out}", "grasp_planner=highest_point", "num_workers=1", *overrides],
    )


def test_evaluate_composes_with_every_planner_and_experiment() -> None:
    for planner in sorted(p.stem for p in (CONFIG_DIR / "grasp_planner").glob("*.yaml")):
        cfg = _compose("evaluate", [f"grasp_planner={planner}"])
        assert cfg.grasp_planner._target_ and cfg.grasp_planner._partial_
    for exp in sorted(p.stem for p in (CONFIG_DIR / "experiment").glob("eval_*.yaml")):
        cfg = _compose("evaluate", [f"+experiment={exp}"])
        assert cfg.clutter.protocol._target_ == "graspnet2.eval.clutter.ClutterProtocol"
        if exp.startswith("eval_vgn"):
            assert clutter_protocol(cfg.clutter.protocol).name == exp.removeprefix("eval_")


def test_a_protocol_is_a_group_and_an_old_protocol_name_still_reads() -> None:
    cfg = _compose("evaluate", ["clutter/protocol=vgn_packed", "clutter.protocol.rounds=3"])
    protocol = clutter_protocol(cfg.clutter.protocol)
    assert (protocol.name, protocol.scene, protocol.rounds) == ("vgn_packed", "packed", 3)
    # a config from before the group: the protocol's name reads its file
    assert clutter_protocol(_compose("evaluate", ["clutter.protocol=vgn_pile"]).clutter.protocol)
    assert clutter_protocol("vgn_pile") == clutter_protocol(
        _compose("evaluate", ["clutter/protocol=vgn_pile"]).clutter.protocol
    )
    with pytest.raises(ConfigError, match=r"no protocol 'vgn'; the protocols: \['paper', "):
        clutter_protocol("vgn")
    with pytest.raises(ConfigError, match=r"clutter.protocol.round: unknown key.*rounds"):
        clutter_protocol({**to_container(cfg.clutter.protocol), "round": 3})


def test_rahp_and_clutter_reports_and_resume(dataset: Path, meshes: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    overrides = [
        f"rahp.datasets=[{dataset}]",
        "rahp.max_views=4",
        # VGN's rule (a round ends after 2 failures in a row) keeps the rounds short; the
        # paper's 10-attempt rule, several rounds per seed and resuming an interrupted round
        # are tested on their own in tests/unit/test_clutter.py. One round per set here: the
        # cost is the simulated grasps (about a second each)
        "clutter/protocol=vgn_pile",
        "clutter.rounds=1",
        "clutter.seeds=[0]",
        f"clutter.known_objects=[{{_target_: graspnet2.objects.MeshFolderConfig, root: {meshes}}}]",
        "objects=random_urdfs",
        "objects.limit=8",  # novel piles of 5 drawn from 8 (loading them is part of the cost)
        # the simulated depth camera at 320 x 240 (rendering and cropping scale with pixels)
        "+clutter.world.intrinsics={width: 320, height: 240, fx: 307.5, fy: 307.5, "
        "cx: 159.5, cy: 119.5}",
    ]
    metrics = run(_evaluate(out, *overrides))
    for name in ("report.md", "report.json", "rahp.json", "pr_curves.png", "calibration.json",
                 "clutter.json", "clutter.png"):  # fmt: skip
        assert (out / name).is_file(), name
    report = json.loads((out / "report.json").read_text())
    assert report["rahp"]["quickstart"]["metrics"]["num_views"] == 4
    # the view-averaged readings beside the pooled one, from the same per-view records
    from graspnet2.eval.rahp import ViewPredictions, ViewRecord, per_view_recall

    lines = (out / "rahp" / "quickstart.jsonl").read_text().splitlines()[1:]
    views = [ViewRecord.from_json(json.loads(line)) for line in lines]
    views = [ViewPredictions(v.confidence, v.positive, v.label_confidence) for v in views]
    m = report["rahp"]["quickstart"]["metrics"]
    for at in (99, 95, 90):
        assert m[f"view_recall_at_p{at}"] == pytest.approx(per_view_recall(views, at / 100))
        assert f"mean_recall_at_p{at}" in m
    assert report["rahp"]["quickstart"]["top_k"]["k"][0] == 1
    assert "per-view RAHP (oracle t)" in (out / "report.md").read_text()
    assert 0.0 <= metrics["rahp"] <= 1.0
    # calibration.json: the threshold at every precision target, a stricter one never lower
    cal = json.loads((out / "calibration.json").read_text())
    table = cal["thresholds_at_precision"]
    assert set(table) == {"0.99", "0.95", "0.9", "0.5"}
    assert table["0.99"] == cal["category_threshold"]
    reached = [table[k] for k in ("0.5", "0.9", "0.95", "0.99") if table[k] is not None]
    assert reached == sorted(reached)
    for s in ("known", "novel"):
        summary = report["clutter"]["sets"][s]
        assert summary["rounds"] == 1 and summary["attempts"] >= 1
        assert 0 <= summary["removed"] <= summary["objects"]
        assert metrics[f"clutter/{s}/success_rate"] == pytest.approx(
            summary["successes"] / summary["attempts"]
        )
        assert sum(summary["attempt_reasons"].values()) == summary["attempts"]
        # the new records say what stopped every short approach
        assert "unrecorded" not in summary["stopped_short_by"]
    assert "| known | 1 |" in (out / "report.md").read_text()
    assert "- known: attempts " in (out / "report.md").read_text()
    # the same command again resumes: nothing is re-run, the same numbers come back
    rounds = sorted((out / "clutter").rglob("round*.json"))
    stamps = [p.stat().st_mtime_ns for p in rounds]
    again = run(_evaluate(out, *overrides))
    assert [p.stat().st_mtime_ns for p in rounds] == stamps
    assert again["clutter/known/success_rate"] == metrics["clutter/known/success_rate"]
    assert again["rahp"] == metrics["rahp"]
    # results recorded before planners named their class (kind: highest_point) resume too
    record = json.loads((out / "planner.json").read_text())
    node = record["grasp_planner"]
    assert node.pop("_target_").endswith("HighestPointPlanner") and node.pop("_partial_")
    record["grasp_planner"] = {"kind": "highest_point", **node}
    (out / "planner.json").write_text(json.dumps(record))
    assert run(_evaluate(out, *overrides))["rahp"] == metrics["rahp"]
    # another planner configuration never resumes into those results
    with pytest.raises(ConfigError, match="another planner configuration"):
        run(_evaluate(out, *overrides, "grasp_planner.depth_m=0.02"))


def test_bad_task_planner_and_missing_data(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="tasks"):
        run(_evaluate(tmp_path / "a", "tasks=[nope]"))
    with pytest.raises(ConfigError, match=r"grasp_planner._target_='nope' cannot be imported"):
        run(_evaluate(tmp_path / "b", "grasp_planner._target_=nope"))
    with pytest.raises(ConfigError, match=r"grasp_planner.radius: unknown key.*radius_m"):
        run(_evaluate(tmp_path / "b", "+grasp_planner.radius=0.1"))
    with pytest.raises(ConfigError, match="none of rahp.datasets"):
        run(
            _evaluate(
                tmp_path / "c",
                "tasks=[rahp]",
                f"rahp.datasets=[{tmp_path}/missing]",
                "rahp.generate_if_missing.enabled=false",  # else a small set is generated
            )
        )


def test_a_mistyped_split_or_view_count_is_named(dataset: Path, tmp_path: Path) -> None:
    # a split that does not exist would evaluate zero views without a word
    base = ["tasks=[rahp]", "grasp_planner=highest_point", f"rahp.datasets=[{dataset}]"]
    with pytest.raises(ConfigError, match="rahp.split='tset': must be one of"):
        run(_evaluate(tmp_path / "a", *base, "rahp.split=tset"))
    with pytest.raises(ConfigError, match="rahp.max_views='all'"):
        run(_evaluate(tmp_path / "b", *base, "rahp.max_views=all"))


def test_rahp_judged_by_simulated_execution(dataset: Path, tmp_path: Path, monkeypatch) -> None:
    """rahp.judge=sim from the config: the top grasps of a view are executed, in their own
    records file, and the report names the judge."""
    from graspnet2.eval.judges import simulated

    executed: list[int] = []
    real_check = simulated.SimulatedScene.check

    def counting(self, grasps):
        result = real_check(self, grasps)
        executed.append(len(result.outcome))
        return result

    monkeypatch.setattr(simulated.SimulatedScene, "check", counting)
    out = tmp_path / "sim"
    base = [f"rahp.datasets=[{dataset}]", "rahp.max_views=1", "tasks=[rahp]"]
    run(_evaluate(out, *base, "rahp.judge=sim", "rahp.sim.max_grasps=2"))
    lines = (out / "rahp" / "quickstart-sim.jsonl").read_text().splitlines()
    header, view = json.loads(lines[0]), json.loads(lines[1])
    assert header["config"]["max_grasps"] == 2 and len(lines) == 2
    assert len(view["outcome"]) == min(2, view["num_returned"]) >= 1
    assert set(view["outcome"]) <= {0, 1, 2, 4}  # positive, collision, no object, not lifted
    # the recorded outcomes are those of simulated executions (not the analytic check's)
    assert sum(executed) == len(view["outcome"])
    report = json.loads((out / "report.json").read_text())
    assert report["rahp"]["quickstart"]["judge"] == "sim"
    assert "Judge: sim." in (out / "report.md").read_text()
    assert not (out / "rahp" / "quickstart.jsonl").exists()  # the analytic records: not run
    with pytest.raises(ConfigError, match="rahp.judge"):
        run(_evaluate(tmp_path / "bad", *base, "rahp.judge=physics"))
