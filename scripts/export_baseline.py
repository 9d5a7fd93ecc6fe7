"""Ship a trained baseline: slim its checkpoint into models/baselines/ (docs/baselines.md).

    python scripts/export_baseline.py outputs/baseline_gqcnn/runs/<time> models/baselines/gqcnn.ckpt

RUN is a ``train.py +experiment=baseline_*`` run directory (or one checkpoint in it). From a
directory, the checkpoint of the epoch with the best ``val/ap`` in its CSV metrics among those
saved is taken. The output keeps the network and its settings (``weights_only`` loadable), the
validation metrics of that epoch and provenance, and is at most 5 MB.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

from graspnet2.baselines.export import export_baseline


def _val_rows(run: Path) -> list[dict[str, float]]:
    rows = []
    for path in sorted(run.glob("csv/**/metrics.csv")):
        with path.open() as handle:
            for row in csv.DictReader(handle):
                values = {k: float(v) for k, v in row.items() if v not in ("", None)}
                if "val/ap" in values:
                    rows.append(values)
    return rows


def pick(run: Path) -> tuple[Path, dict[str, float]]:
    """The saved checkpoint with the best val/ap, and that epoch's validation metrics."""
    if run.is_file():
        return run, {}
    rows = {int(r["epoch"]): r for r in _val_rows(run)}
    best: tuple[float, Path, dict[str, float]] | None = None
    for ckpt in sorted((run / "checkpoints").glob("*.ckpt")):
        m = re.search(r"epoch(\d+)", ckpt.name)
        if m is None:
            continue
        row = rows.get(int(m.group(1)))
        if row is not None and (best is None or row["val/ap"] > best[0]):
            best = (row["val/ap"], ckpt, row)
    if best is None:
        last = run / "checkpoints" / "last.ckpt"
        if not last.is_file():
            raise SystemExit(f"no checkpoint in {run / 'checkpoints'}")
        return last, rows[max(rows)] if rows else {}
    return best[1], best[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--note", default="", help="free text stored in the provenance")
    args = parser.parse_args()
    ckpt, row = pick(args.run)
    metrics = {k: v for k, v in row.items() if k.startswith("val/") or k == "epoch"}
    provenance = {"source": str(ckpt), "note": args.note}
    export_baseline(ckpt, args.out, metrics=metrics, provenance=provenance)
    size = args.out.stat().st_size
    print(json.dumps({"from": str(ckpt), "to": str(args.out), "bytes": size, **metrics}, indent=1))


if __name__ == "__main__":
    main()
