"""Where a planner's clutter attempts stopped short: one line per group of its round records.

A grasp whose approach a contact stopped before its planned depth (``approach_fraction`` below
``FULL_APPROACH``) often closes above the object and misses. The round records say what the
approach touched (an object of the round, the ground), with which gripper part, and how high
above the planned fingertips; this groups the counted attempts of one or more clutter result
folders by that and prints how each group fared.

    python scripts/short_approaches.py outputs/clutter_release/NAME/graspnet2/clutter/paper/novel
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from graspnet2.eval.clutter.protocol import AttemptRecord, RoundRecord
from graspnet2.eval.clutter.summary import is_short_approach, stopped_by
from graspnet2.sim.gripper_config import COLLISION_AT_PREGRASP


def _group(a: AttemptRecord) -> str:
    """ "full approach", or "short: <what> by <part>" for an attempt that stopped short (the
    summary's rule: a collision at the pre-grasp pose is no short approach)."""
    if not is_short_approach(a):
        return "full approach" if a.reason != COLLISION_AT_PREGRASP else a.reason
    what = stopped_by(a)
    if what == "object" and a.held_object is not None and a.approach_touched == [a.held_object]:
        what = "the object it then held"
    return f"short: {what} by {a.touch_part or '?'}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="clutter set folders (rounds/)")
    args = parser.parse_args()
    groups: dict[str, list[AttemptRecord]] = defaultdict(list)
    for folder in args.folders:
        for path in sorted((folder / "rounds").glob("*.json")):
            for a in RoundRecord.load(path).attempts:
                if a.counted and a.executed:
                    groups[_group(a)].append(a)
    head = ("group", "n", "success", "fraction", "depth mm", "above tips mm")
    print(f"{head[0]:<34} {head[1]:>4} {head[2]:>8} {head[3]:>9} {head[4]:>9} {head[5]:>14}")
    for name, rows in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        sr = np.mean([a.success for a in rows])
        frac = np.median([a.approach_fraction or 0.0 for a in rows])
        depth = [1e3 * a.depth_m for a in rows if a.depth_m is not None]
        above = [1e3 * a.touch_above_tips_m for a in rows if a.touch_above_tips_m is not None]
        med = lambda v: f"{np.median(v):.1f}" if v else "-"  # noqa: E731
        print(f"{name:<34} {len(rows):>4} {sr:>8.2f} {frac:>9.2f} {med(depth):>9} {med(above):>14}")


if __name__ == "__main__":
    main()
