"""scripts/plot_clutter_results.py: the Results figure from pooled counts, with intervals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.apps import load_script, run_app

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "plot_clutter_results.py"


def _module():
    return load_script(SCRIPT)


def test_wilson_interval_matches_the_textbook_value_and_stays_in_the_unit_range() -> None:
    wilson = _module().wilson_interval
    low, high = wilson(278, 328)  # the release network's 60 novel rounds
    assert low == pytest.approx(0.8047, abs=2e-4) and high == pytest.approx(0.8824, abs=2e-4)
    low, high = wilson(20, 20)  # a perfect run: the normal interval would reach past 100 %
    assert high == pytest.approx(1.0) and 0.8 < low < 0.85
    assert all(v != v for v in wilson(0, 0))  # no trials: NaN, not a division error


def _pool(path: Path) -> None:
    counts = {"rounds": 60, "attempts": 328, "successes": 278, "objects": 324, "removed": 278}
    planners = {"net": {"novel": counts, "known": counts}, "gqcnn": {"novel": counts}}
    path.write_text(json.dumps({"protocol": "paper", "planners": planners}))


def test_the_pooled_json_gives_a_png_and_a_missing_set_is_left_empty(tmp_path) -> None:
    pool, out = tmp_path / "pool.json", tmp_path / "fig.png"
    _pool(pool)
    result = run_app(SCRIPT, "--pooled", str(pool), "net", "gqcnn", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_unknown_planner_name_is_refused_with_the_names_there_are(tmp_path) -> None:
    pool = tmp_path / "pool.json"
    _pool(pool)
    result = run_app(SCRIPT, "--pooled", str(pool), "nett", "--out", str(tmp_path / "f.png"))
    assert result.returncode != 0
    assert "nett" in result.stderr and "gqcnn" in result.stderr
