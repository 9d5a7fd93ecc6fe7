"""What a planner's grasps of an agreement study did in the simulator, by rank, object mass and
the check's verdict (docs/model_card.md, "What the first 5 grasps do in the simulator"):

    python scripts/agreement_breakdown.py outputs/agreement/shipped_test_p0 \\
        outputs/agreement/shipped_test_p1 --planner network --check pad_8mm_mu_0.6 \\
        --json docs/figures/agreement_shipped_test.json

It reads the ``records.jsonl`` of ``scripts/agreement_study.py`` study directories (its
``--pool`` gives the confusion matrices; this gives the lift rate of each slice):

* ``by_rank``: the share of the k-th grasps that lifted and that the check passed;
* ``by_mass_kg``: the same by the mass of the object the grasp point lies on (bins of
  :data:`MASS_EDGES_KG`; ``no_object`` where the check names no object: it found a collision
  first);
* ``by_check``: per check outcome (positive, collision, no_force_closure, ...), how many
  grasps and how many lifted;
* ``sim_failures``: the simulator's reasons of the grasps that failed;
* ``lift_rate`` and ``check_rate`` over all of them, and ``per_view_lift_rate`` (each view's
  share, averaged over the views with grasps: the top-k precision under execution). Give
  ``--planner`` for a study of several planners, and each study directory once.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from graspnet2.atomic import atomic_write_json

#: upper edges (kg) of the mass bins; the last bin is open
MASS_EDGES_KG = (0.05, 0.1, 0.2, 0.3)


def load_records(folders: list[Path], planner: str | None = None) -> list[dict[str, Any]]:
    """The grasp records of the studies (the first line of each file is its header)."""
    records = []
    for folder in folders:
        for line in (folder / "records.jsonl").read_text().splitlines()[1:]:
            records += [
                r for r in json.loads(line)["records"] if planner is None or r["planner"] == planner
            ]
    return records


def _rates(records: list[dict[str, Any]], check: str) -> dict[str, Any]:
    n = len(records)
    lifted = sum(r["sim"]["success"] for r in records)
    passed = sum(r["check"][check] == "positive" for r in records)
    return {
        "grasps": n,
        "lift_rate": lifted / n if n else None,
        "check_rate": passed / n if n else None,
    }


def _mass_bin(mass_kg: float | None) -> str:
    if mass_kg is None:
        return "no_object"
    lower = 0.0
    for edge in MASS_EDGES_KG:
        if mass_kg < edge:
            return f"{lower:g}-{edge:g}"
        lower = edge
    return f">={lower:g}"


def breakdown(records: list[dict[str, Any]], check: str) -> dict[str, Any]:
    """The slices of the module docstring."""
    by_rank: dict[int, list] = defaultdict(list)
    by_mass: dict[str, list] = defaultdict(list)
    by_check: dict[str, list] = defaultdict(list)
    views: dict[tuple, list] = defaultdict(list)
    for r in records:
        by_rank[r["rank"]].append(r)
        by_mass[_mass_bin(r["object_mass_kg"])].append(r)
        by_check[r["check"][check]].append(r)
        views[(r["scene_id"], r["view_index"])].append(r["sim"]["success"])
    lowers = (0.0, *MASS_EDGES_KG[:-1])
    order = [f"{lo:g}-{hi:g}" for lo, hi in zip(lowers, MASS_EDGES_KG, strict=True)]
    order += [f">={MASS_EDGES_KG[-1]:g}", "no_object"]
    return {
        "check": check,
        **_rates(records, check),
        "views": len(views),
        "per_view_lift_rate": (
            sum(sum(v) / len(v) for v in views.values()) / len(views) if views else None
        ),
        "by_rank": {str(k): _rates(by_rank[k], check) for k in sorted(by_rank)},
        "by_mass_kg": {k: _rates(by_mass[k], check) for k in order if k in by_mass},
        "by_check": {
            k: {"grasps": len(v), "lifted": sum(r["sim"]["success"] for r in v)}
            for k, v in sorted(by_check.items())
        },
        "sim_failures": dict(
            Counter(r["sim"]["reason"] for r in records if not r["sim"]["success"]).most_common()
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", type=Path, nargs="+", help="agreement study directories")
    parser.add_argument("--planner", default=None, help="only this planner's grasps")
    parser.add_argument("--check", default="pad_8mm_mu_0.6", help="the check variant to read")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args()
    result = {
        "studies": [str(f) for f in args.folders],
        "planner": args.planner,
        **breakdown(load_records(args.folders, args.planner), args.check),
    }
    if args.json is not None:
        atomic_write_json(args.json, result, indent=1)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
