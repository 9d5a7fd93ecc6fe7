"""Command line: ``python -m graspnet2.vis.object_grasps_cli --db-dir DIR --out FILE.rrd``.

Writes an .rrd of the grasp databases in DIR (paper Fig. 2 style); open it with ``rerun FILE.rrd``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from graspnet2.labelling.database import SUFFIX, GraspDatabase
from graspnet2.vis.rerun_objects import save_object_databases_rrd

log = logging.getLogger("graspnet2.vis")


def main(argv: list[str] | None = None) -> int:
    """Write the .rrd of the grasp databases (the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--db-dir", type=Path, required=True, help="folder of *.grasps.npz")
    parser.add_argument("--out", type=Path, required=True, help="output .rrd path")
    parser.add_argument("--object", action="append", help="only these objects (repeatable)")
    parser.add_argument("--limit", type=int, default=20, help="at most this many objects")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    paths = sorted(args.db_dir.glob(f"*{SUFFIX}"))
    if args.object:
        paths = [p for p in paths if p.name[: -len(SUFFIX)] in set(args.object)]
    if not paths:
        parser.error(f"no grasp databases (*{SUFFIX}) found in {args.db_dir}")
    databases = [GraspDatabase.load(p) for p in paths[: args.limit]]
    out = save_object_databases_rrd(databases, args.out)
    log.info("wrote %s (%d objects); view it with: rerun %s", out, len(databases), out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
