"""scripts/clutter_losses.py: lost objects by rest distance and by the rounds they left."""

from __future__ import annotations

import json
from pathlib import Path

from tests.apps import load_script


def _round(folder: Path, k: int, reasons: list[str], lost: list[tuple[float, float]]) -> None:
    rounds = folder / "clutter" / "paper" / "novel" / "rounds"
    rounds.mkdir(parents=True, exist_ok=True)
    record = {
        "attempts": [{"reason": r} for r in reasons],
        "fell_out": [
            [f"o{i}", f"outside the tote footprint: centre of mass at (x, y) = ({x}, {y}) m"]
            for i, (x, y) in enumerate(lost)
        ],
    }
    (rounds / f"seed0000_round{k:04d}.json").write_text(json.dumps(record))


def test_lost_objects_are_counted_by_distance_and_by_their_rounds(tmp_path) -> None:
    script = load_script("clutter_losses")
    _round(tmp_path / "a", 0, ["success", "success"], [(0.12, -0.01)])  # a clean round
    _round(tmp_path / "a", 1, ["missed", "success"], [(-0.05, 0.25), (3.0, -4.0)])
    _round(tmp_path / "b", 0, ["success"], [])
    lost = script.lost_objects([tmp_path / "a", tmp_path / "b"], "paper", "novel")
    counts = script.summary(lost)
    assert counts["lost"] == 3 and counts["in_rounds_of_only_successes"] == 1
    assert counts["within_m"] == {"0.15": 1, "0.2": 1, "0.3": 2}
    assert counts["farthest_m"] == 4.0
    assert script.summary([])["farthest_m"] is None
