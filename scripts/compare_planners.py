"""Paper Fig. 6 and a Table-I-like comparison from evaluation runs.

    python scripts/compare_planners.py outputs/fig6 outputs/evaluate --out outputs/comparison

Reads every report.json under the given directories (evaluate.py runs, e.g. a Hydra sweep over
planners and num_samples), writes fig6.png (RAHP and time per view against the number of
sampled candidates; the network is a flat line) and table.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from graspnet2.eval.figures import comparison_table, find_runs, plot_sampling_curves


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("roots", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("outputs/comparison"))
    args = parser.parse_args()
    runs = find_runs(*args.roots)
    if not runs:
        raise SystemExit(f"no report.json under {[str(r) for r in args.roots]}")
    args.out.mkdir(parents=True, exist_ok=True)
    plot_sampling_curves(runs, args.out / "fig6.png")
    table = comparison_table(runs)
    (args.out / "table.md").write_text(table + "\n")
    print(table)
    print(f"wrote {args.out / 'fig6.png'} and {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
