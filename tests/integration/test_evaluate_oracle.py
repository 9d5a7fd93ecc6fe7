"""evaluate.py with grasp_planner=label_oracle: composes, skips RAHP, clutter with cached labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh
from hydra import compose, initialize_config_dir
from omegaconf import open_dict

from graspnet2.eval import needs_scene_state
from graspnet2.eval.oracle import LabelOraclePlanner
from graspnet2.pipelines.config import ConfigError, to_container
from graspnet2.pipelines.evaluate import run
from graspnet2.pipelines.grasp_planners import ORACLE_TARGET, build_planner
from graspnet2.pipelines.paths import CONFIG_DIR


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="evaluate", overrides=overrides)


def test_label_oracle_config_composes_and_builds(tmp_path: Path) -> None:
    cfg = _compose(
        [
            "grasp_planner=label_oracle",
            f"paths.output_dir={tmp_path}",
            "grasp_planner.labelling.d_min_m=0.01",
            "gripper=robotiq_2f85",
        ]
    )
    planner = build_planner(cfg.grasp_planner)
    assert isinstance(planner, LabelOraclePlanner) and needs_scene_state(planner)
    assert planner.labelling_config.d_min_m == 0.01
    assert planner.gripper.name == cfg.gripper.name  # the evaluation's gripper
    assert "dmin0.01" in planner.name and Path(cfg.out).name == planner.name
    assert planner.cache_dir.is_relative_to(tmp_path / "evaluate")


def test_the_old_label_planner_node_points_to_the_new_name(tmp_path: Path) -> None:
    """A user config that still sets grasp_planner.label_planner would otherwise be an unknown
    key of the label oracle (its labels made with the defaults if it were ignored)."""
    cfg = _compose(["grasp_planner=label_oracle", f"paths.output_dir={tmp_path}"])
    with open_dict(cfg):
        cfg.grasp_planner.label_planner = {"d_min_m": 0.01}
    with pytest.raises(
        ConfigError, match=r"'grasp_planner.label_planner' is now 'grasp_planner.labelling'"
    ):
        build_planner(cfg.grasp_planner)


def test_an_old_kind_node_names_the_target_to_write(tmp_path: Path) -> None:
    """A user config from before _target_ (``kind: label_oracle``) would otherwise be a node
    without a class; the message says what to write instead."""
    cfg = _compose(["grasp_planner=label_oracle", f"paths.output_dir={tmp_path}"])
    node = {k: v for k, v in to_container(cfg.grasp_planner).items() if k[0] != "_"}
    with pytest.raises(
        ConfigError,
        match=r"'kind: label_oracle' is no longer read.*'_target_: "
        r"graspnet2.eval.oracle.LabelOraclePlanner.from_settings' and '_partial_: true'",
    ):
        build_planner({**node, "kind": "label_oracle"})
    with pytest.raises(ConfigError, match=r"'kind: nope'.*known kinds were \['gqcnn', "):
        build_planner({"kind": "nope"})


def test_evaluate_label_oracle_clutter(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    (meshes / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.03, 0.05, 0.07)).export(meshes / "meshes" / "box.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.08).export(meshes / "meshes" / "can.obj")
    cfg = _compose(
        [
            "grasp_planner=label_oracle",
            f"paths.output_dir={tmp_path}",
            "grasp_planner.labelling.num_points=60",
            "grasp_planner.labelling.num_rotations=12",
            "objects=mesh_folder",
            f"objects.root={meshes}",
            "clutter.sets=[novel]",
            "clutter.rounds=1",
            "num_workers=1",
        ]
    )
    metrics = run(cfg)  # default tasks [rahp, clutter]: RAHP is skipped for an oracle
    assert "rahp" not in metrics
    assert metrics["clutter/novel/completion_rate"] > 0.5
    out = Path(cfg.out)
    report = json.loads((out / "report.json").read_text())
    assert report["rahp"] is None and report["clutter"]["sets"]["novel"]["rounds"] == 1
    cache = sorted((tmp_path / "evaluate" / "label_oracle_databases").glob("*/*.grasps.npz"))
    assert sorted(p.name.split("-")[0] for p in cache) == ["box", "can"]


def test_other_planners_reports_show_the_oracle_as_ceiling(tmp_path: Path) -> None:
    from graspnet2.atomic import atomic_write_json
    from graspnet2.pipelines.evaluate import oracle_references
    from graspnet2.pipelines.evaluate_report import markdown_report

    cfg = _compose(["grasp_planner=highest_point", f"paths.output_dir={tmp_path}"])
    out = Path(cfg.out)
    summary = {
        "rounds": 20, "attempts": 100, "success_rate": 0.9, "completion_rate": 0.88,
        "success_rate_std": 0.0, "completion_rate_std": 0.0, "planner_seconds_mean": 0.2,
    }  # fmt: skip
    oracle = {"_target_": ORACLE_TARGET}
    for name, node, protocol in (
        ("label_oracle_x", oracle, "paper"),
        ("label_oracle_old", {"kind": "label_oracle"}, "paper"),  # a run from before _target_
        ("label_oracle_vgn", oracle, "vgn_pile"),
        ("other", {"_target_": "graspnet2.baselines.highest_point.HighestPointPlanner"}, "paper"),
    ):
        atomic_write_json(
            out.parent / name / "planner.json",
            {"grasp_planner": {**node, "name": name}, "gripper": to_container(cfg.gripper)},
        )
        atomic_write_json(
            out.parent / name / "clutter.json",
            {"protocol": {"name": protocol}, "sets": {"novel": summary}},
        )
    refs = oracle_references(out, cfg)
    assert list(refs) == ["label_oracle_old", "label_oracle_x"]  # same protocol and gripper
    refs.pop("label_oracle_old")
    mine = {"protocol": {"name": "paper"}, "sets": {"novel": {**summary, "success_rate": 0.5}}}
    text = markdown_report("highest_point", None, mine, refs)
    assert "label_oracle_x (label oracle, privileged ceiling) | 20 | 100 | 90.0 %" in text
    assert "grasp_planner=label_oracle" in markdown_report("highest_point", None, mine, {})
    assert "label oracle" not in markdown_report("label_oracle_x", None, mine, None)
