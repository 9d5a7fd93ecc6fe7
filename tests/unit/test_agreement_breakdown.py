"""scripts/agreement_breakdown.py: lift and check rates of a study's grasps, sliced."""

from __future__ import annotations

import json
from pathlib import Path

from tests.apps import load_script


def _record(rank: int, mass: float | None, check: str, lifted: bool, view: int) -> dict:
    return {
        "planner": "network",
        "scene_id": "s0",
        "view_index": view,
        "rank": rank,
        "object_mass_kg": mass,
        "check": {"pad_8mm_mu_0.6": check},
        "sim": {"success": lifted, "reason": "success" if lifted else "slipped during the lift"},
    }


def _study(folder: Path, views: list[list[dict]]) -> Path:
    folder.mkdir(parents=True)
    lines = [json.dumps({"format": "graspnet2.agreement_records"})]
    lines += [json.dumps({"records": v}) for v in views]
    (folder / "records.jsonl").write_text("\n".join(lines) + "\n")
    return folder


def test_rates_by_rank_mass_and_check(tmp_path) -> None:
    script = load_script("agreement_breakdown")
    a = _study(
        tmp_path / "a",
        [
            [_record(0, 0.02, "positive", True, 0), _record(1, 0.25, "positive", False, 0)],
            [_record(0, None, "collision", True, 1), _record(1, 0.5, "no_force_closure", False, 1)],
        ],
    )
    other = _record(0, 0.02, "positive", True, 2) | {"planner": "pointnetgpd"}
    b = _study(tmp_path / "b", [[_record(0, 0.07, "positive", True, 3), other]])
    records = script.load_records([a, b], "network")
    assert len(records) == 5  # the other planner's grasp is left out
    result = script.breakdown(records, "pad_8mm_mu_0.6")
    assert result["grasps"] == 5 and result["lift_rate"] == 3 / 5 and result["check_rate"] == 3 / 5
    assert result["views"] == 3 and result["per_view_lift_rate"] == (0.5 + 0.5 + 1.0) / 3
    assert result["by_rank"]["0"] == {"grasps": 3, "lift_rate": 1.0, "check_rate": 2 / 3}
    assert result["by_rank"]["1"]["lift_rate"] == 0.0
    masses = result["by_mass_kg"]
    assert list(masses) == ["0-0.05", "0.05-0.1", "0.2-0.3", ">=0.3", "no_object"]
    assert masses["no_object"] == {"grasps": 1, "lift_rate": 1.0, "check_rate": 0.0}
    assert result["by_check"]["collision"] == {"grasps": 1, "lifted": 1}
    assert result["sim_failures"] == {"slipped during the lift": 2}
