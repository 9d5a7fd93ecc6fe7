"""Where a clutter run's completion is lost: the objects that left the tote's footprint.

Completion counts an object as lost once its centre of mass is beyond the footprint (the tote's
half-width plus ``drop.footprint_tolerance_m``) after an attempt. This reads the rounds'
records (``DIR/clutter/<protocol>/<set>/rounds/*.json``) and counts the lost objects by how far
out they came to rest (the larger of |x| and |y|, metres), and how many were lost in rounds
whose every attempt succeeded (pushed over the line while their neighbours were lifted away):

    python scripts/clutter_losses.py outputs/clutter_session/aug5k_conf/graspnet2 \\
        outputs/clutter_tune/aug5k_conf/graspnet2 --set novel
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

#: the "centre of mass at (x, y) = (X, Y) m" of a lost object's reason
_XY = re.compile(r"\(x, y\) = \(([-\d.eE+]+), ([-\d.eE+]+)\)")
#: edges (metres from the centre, the larger of |x| and |y|) of the distance histogram
EDGES_M = (0.15, 0.2, 0.3)


def lost_objects(folders: list[Path], protocol: str, set_name: str) -> list[dict[str, Any]]:
    """Every object lost during an attempt in the folders' rounds: its rest distance from the
    centre (None where the reason holds no position) and whether its round had only successes.
    """
    lost = []
    for folder in folders:
        for path in sorted((folder / "clutter" / protocol / set_name / "rounds").glob("*.json")):
            record = json.loads(path.read_text())
            clean = all(a.get("reason") == "success" for a in record.get("attempts", []))
            for name, reason in record.get("fell_out", []):
                match = _XY.search(reason)
                far = None if match is None else max(abs(float(v)) for v in match.groups())
                lost.append({"name": name, "distance_m": far, "only_successes": clean})
    return lost


def summary(lost: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts: all, within each of :data:`EDGES_M`, in rounds of only successes."""
    known = [o["distance_m"] for o in lost if o["distance_m"] is not None]
    return {
        "lost": len(lost),
        "within_m": {str(edge): sum(d <= edge for d in known) for edge in EDGES_M},
        "in_rounds_of_only_successes": sum(o["only_successes"] for o in lost),
        "farthest_m": max(known, default=None),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", type=Path, nargs="+", help="evaluate.py planner folders")
    parser.add_argument("--set", dest="set_name", default="novel")
    parser.add_argument("--protocol", default="paper")
    args = parser.parse_args()
    lost = lost_objects(args.folders, args.protocol, args.set_name)
    print(json.dumps(summary(lost), indent=1))


if __name__ == "__main__":
    main()
