"""The README's Results figure: clutter-removal success and completion per planner and object
set, read from the clutter summaries of ``evaluate.py`` runs.

    python scripts/plot_clutter_results.py --out docs/figures/clutter_results.png \\
        "label oracle=outputs/clutter_agreed/label_oracle/label_oracle_dmin0.01_n600" \\
        "PointNetGPD-style=outputs/clutter_calibrated/pointnetgpd/pointnetgpd_n500" ...

Each ``NAME=DIR`` names a planner's result folder (``DIR/clutter/<protocol>/<set>/summary.json``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from graspnet2.vis.plots.canvas import new_figure, save_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("results", nargs="+", help="NAME=DIR")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--sets", nargs="+", default=["novel", "known"])
    parser.add_argument("--out", type=Path, default=Path("docs/figures/clutter_results.png"))
    args = parser.parse_args()
    names, values = [], []
    for entry in args.results:
        name, folder = entry.split("=", 1)
        row = []
        for s in args.sets:
            summary = json.loads(
                (Path(folder) / "clutter" / args.protocol / s / "summary.json").read_text()
            )
            row += [summary["success_rate"], summary["completion_rate"]]
        names.append(name)
        values.append(row)
    data = 100 * np.asarray(values)
    fig = new_figure(figsize=(9, 3.8), layout="constrained")
    ax = fig.add_subplot()
    labels = [f"{s} {m}" for s in args.sets for m in ("success", "completion")]
    width = 0.8 / len(labels)
    x = np.arange(len(names))
    for j, label in enumerate(labels):
        bars = ax.bar(x + (j - (len(labels) - 1) / 2) * width, data[:, j], width, label=label)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel("%")
    ax.set_ylim(0, 118)
    ax.set_title(f"Simulated clutter removal ({args.protocol} protocol, 20 rounds per set, seed 0)")
    ax.legend(fontsize=8, ncols=len(labels), loc="upper center")
    print(save_figure(fig, args.out))


if __name__ == "__main__":
    main()
