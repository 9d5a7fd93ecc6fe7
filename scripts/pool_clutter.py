"""Clutter-removal rates pooled over several ``evaluate.py`` runs of one planner (e.g. seed 0
in one run, seeds 1 and 2 in another): attempts, successes, objects and removals are summed,
so every round counts once and every object once.

    python scripts/pool_clutter.py --out docs/figures/clutter_seeds012.json \\
        "graspnet2=outputs/a/graspnet2,outputs/b/graspnet2" \\
        "PointNetGPD-style=outputs/c/pointnetgpd_n500,outputs/d/pointnetgpd_n500"

Each ``NAME=DIR[,DIR...]`` names a planner's result folders (``DIR/clutter/<protocol>/<set>/
summary.json``); a set missing from a folder is skipped there. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

KEYS = ("rounds", "attempts", "successes", "objects", "removed", "fell_out")


def pooled(folders: list[Path], protocol: str, set_name: str) -> dict[str, float] | None:
    """The summed counts of ``set_name`` over ``folders`` and their rates (None: no run)."""
    total = dict.fromkeys(KEYS, 0)
    seeds: list[str] = []
    for folder in folders:
        path = folder / "clutter" / protocol / set_name / "summary.json"
        if not path.is_file():
            continue
        summary = json.loads(path.read_text())
        for key in KEYS:
            total[key] += int(summary[key])
        seeds += sorted(summary["per_seed"])
    if not total["rounds"]:
        return None
    return {
        **total,
        "seeds": ",".join(seeds),
        "success_rate": total["successes"] / total["attempts"],
        "completion_rate": total["removed"] / total["objects"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("results", nargs="+", help="NAME=DIR[,DIR...]")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--sets", nargs="+", default=["novel", "known"])
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    report: dict[str, dict] = {}
    print("| planner | set | seeds | rounds | SR | CR | attempts | fell out |")
    print("|---|---|---|---|---|---|---|---|")
    for entry in args.results:
        name, folders = entry.split("=", 1)
        paths = [Path(f) for f in folders.split(",")]
        report[name] = {}
        for set_name in args.sets:
            row = pooled(paths, args.protocol, set_name)
            if row is None:
                continue
            report[name][set_name] = row
            print(
                f"| {name} | {set_name} | {row['seeds']} | {row['rounds']} | "
                f"{100 * row['success_rate']:.1f} % ({row['successes']} / {row['attempts']}) | "
                f"{100 * row['completion_rate']:.1f} % ({row['removed']} / {row['objects']}) | "
                f"{row['attempts']} | {row['fell_out']} |"
            )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"protocol": args.protocol, "planners": report}, indent=1))


if __name__ == "__main__":
    main()
