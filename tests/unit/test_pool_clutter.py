"""scripts/pool_clutter.py: rates pooled over runs count every attempt and object once."""

from __future__ import annotations

import json
from pathlib import Path

from tests.apps import run_app

REPO = Path(__file__).resolve().parents[2]


def _summary(root: Path, set_name: str, seed: str, attempts, successes, objects, fell) -> None:
    path = root / "clutter" / "paper" / set_name / "summary.json"
    path.parent.mkdir(parents=True)
    values = {"rounds": 20, "attempts": attempts, "successes": successes, "objects": objects}
    values |= {"removed": successes, "fell_out": fell, "per_seed": {seed: {}}}
    path.write_text(json.dumps(values))


def test_two_runs_are_pooled_by_counts_not_by_averaging_rates(tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    _summary(a, "novel", "0", 10, 5, 6, 1)  # 50 % of attempts
    _summary(b, "novel", "1", 30, 27, 30, 2)  # 90 %
    out = tmp_path / "pooled.json"
    result = run_app(REPO / "scripts" / "pool_clutter.py", f"net={a},{b}", "--out", str(out))
    assert result.returncode == 0, result.stderr
    row = json.loads(out.read_text())["planners"]["net"]["novel"]
    assert row["attempts"] == 40 and row["successes"] == 32 and row["rounds"] == 40
    assert row["success_rate"] == 32 / 40  # not the mean of 0.5 and 0.9
    assert row["completion_rate"] == 32 / 36 and row["fell_out"] == 3
    assert row["seeds"] == "0,1"
    assert "known" not in json.loads(out.read_text())["planners"]["net"]  # no known run
    assert "| net | novel | 0,1 | 40 | 80.0 %" in result.stdout
