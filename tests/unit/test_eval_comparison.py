"""Fig. 6 / Table I comparison from evaluation reports (eval/comparison.py, vis/plots)."""

from __future__ import annotations

import json
from pathlib import Path

from graspnet2.eval.comparison import comparison_table, find_runs
from graspnet2.vis.plots import plot_sampling_curves


def _report(
    path: Path, kind: str, name: str, rahp: float, seconds: float, samples=None, clutter=None
):
    path.mkdir(parents=True)
    planner = {"kind": kind, "name": name}
    if samples is not None:
        planner["num_samples"] = samples
    metrics = {"rahp": rahp, "average_precision": rahp / 2, "seconds_per_view": seconds}
    report = {"planner": planner, "rahp": {"all": {"metrics": metrics}}}
    if clutter:
        report["clutter"] = {"sets": clutter}
    (path / "report.json").write_text(json.dumps(report))


def test_runs_are_collected_into_a_table_and_fig6(tmp_path: Path) -> None:
    sets = {"known": {"success_rate": 0.5, "completion_rate": 0.75, "rounds": 20}}
    _report(tmp_path / "net", "network", "graspnet2", 0.3, 0.1, clutter=sets)
    for n, r in ((500, 0.1), (1000, 0.2)):
        _report(tmp_path / f"gq{n}", "gqcnn", f"gqcnn_n{n}", r, n / 1000, samples=n)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "report.json").write_text("{not json")
    runs = find_runs(tmp_path)
    assert sorted(r.name for r in runs) == ["gqcnn_n1000", "gqcnn_n500", "graspnet2"]
    gq = {r.num_samples: r for r in runs if r.kind == "gqcnn"}
    assert gq[1000].rahp == 0.2 and gq[500].seconds_per_view == 0.5
    table = comparison_table(runs)
    assert "| graspnet2 | 30.0 % | 15.0 % | 100 | 50.0 % | 75.0 % | n/a | n/a | 20 |" in table
    png = plot_sampling_curves(runs, tmp_path / "fig6.png")
    assert png.stat().st_size > 10_000


def test_a_report_names_its_planner_by_the_class_of_its_target(tmp_path: Path) -> None:
    target = "graspnet2.baselines.planners.GQCNNPlanner.from_checkpoint"
    _report(tmp_path / "gq", "?", "gqcnn_n500", 0.1, 0.5, samples=500)
    report = json.loads((tmp_path / "gq" / "report.json").read_text())
    report["planner"] = {"_target_": target, "name": "gqcnn_n500", "num_samples": 500}
    (tmp_path / "gq" / "report.json").write_text(json.dumps(report))
    assert [r.kind for r in find_runs(tmp_path)] == ["GQCNNPlanner"]
