"""Paper Fig. 6 and a Table-I-like comparison from evaluation runs and agreement studies.

    python scripts/compare_planners.py outputs/fig6 outputs/evaluate --out outputs/comparison
    python scripts/compare_planners.py --agreement outputs/agreement/all_s* \
        --out docs/figures

Reads every report.json under the given directories (evaluate.py runs, e.g. a Hydra sweep over
planners and num_samples) and the records of agreement studies (scripts/agreement_study.py:
every planner's top-k grasps on the same views, judged by the analytic check and by simulated
execution). Writes fig6.png (recall at 99 / 95 / 90 % precision and AP per planner, one panel
per judge, pooled over the views and averaged over them, and recall at 99 % against the
grasps kept per view: graspnet2.eval.rahp.views), fig6_sampling.png (RAHP and time per view
against the number of sampled candidates, when the runs sweep it) and table.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from graspnet2.eval.comparison import comparison_table, find_runs
from graspnet2.eval.rahp import LEVELS, levels_table, rows_from_agreement, rows_from_reports
from graspnet2.vis.plots import plot_levels, plot_sampling_curves


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("roots", nargs="*", type=Path)
    parser.add_argument("--agreement", nargs="*", type=Path, default=[])
    parser.add_argument(
        "--judges", nargs="*", default=["labels", "sim"], help="agreement judges to draw"
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/comparison"))
    args = parser.parse_args()
    runs = find_runs(*args.roots) if args.roots else []
    rows = rows_from_reports([r.path for r in runs]) if runs else []
    if args.agreement:
        rows += [r for r in rows_from_agreement(args.agreement) if r.judge in args.judges]
    if not runs and not rows:
        raise SystemExit(f"no report.json under {[str(r) for r in args.roots]} and no study")
    args.out.mkdir(parents=True, exist_ok=True)
    parts = []
    if rows:
        plot_levels(rows, args.out / "fig6.png", LEVELS)
        parts += ["## Recall at high precision per planner", "", levels_table(rows), ""]
    if runs:
        if any(r.num_samples is not None for r in runs):
            plot_sampling_curves(runs, args.out / "fig6_sampling.png")
        parts += ["## Evaluation runs (Table I analogue)", "", comparison_table(runs), ""]
    table = "\n".join(parts)
    (args.out / "table.md").write_text(table + "\n")
    print(table)
    print(f"wrote {args.out / 'fig6.png'} and {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
