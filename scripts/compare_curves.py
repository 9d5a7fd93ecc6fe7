"""Validation curves of several trainings on one plot, against samples seen (an equal-budget
comparison, e.g. the resolution pair of docs/model_card.md):

    python scripts/compare_curves.py 'outputs/study_fine_base/runs/*=SA 1024' \\
        'outputs/study_sa2048/runs/*=SA 2048' --json docs/figures/resolution_pair.json \\
        --png docs/figures/resolution_pair.png

Each ``GLOB=LABEL`` names one training's run folders (its sessions, joined by global step as
``scripts/release_curve.py`` joins them). The JSON holds, per training, the samples seen and
every validation series; the plot shows rotation validity and top-5 by confidence.
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path
from typing import Any

from graspnet2.atomic import atomic_write_json
from graspnet2.siblings import load_sibling

_curve = load_sibling(__file__, "release_curve")  # joined_rows: sessions by global step

PLOTTED = ("val/rotation_valid", "val/top5_precision_by_confidence")


def training_curves(pattern: str) -> dict[str, Any]:
    """``{"samples_seen", "curves": {metric: [[samples, value], ...]}}`` of one training."""
    runs = [Path(p) for p in glob.glob(pattern) if Path(p, "config.yaml").is_file()]
    series, batch = _curve.joined_rows(runs)
    if not batch:
        raise SystemExit(f"no run with metrics under {pattern}")
    curves = {
        key: [[(step + 1) * batch, value] for step, value in sorted(values.items())]
        for key, values in series.items()
        if key.startswith("val/")
    }
    seen = max((s for c in curves.values() for s, _ in c), default=0)
    return {
        "runs": sorted(map(str, runs)),
        "batch_size": batch,
        "samples_seen": seen,
        "curves": curves,
    }


def plot(result: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(5.5 * len(PLOTTED), 4))
    for ax, key in zip(axes, PLOTTED, strict=True):
        for label, training in result.items():
            points = training["curves"].get(key) or []
            if points:
                x, y = zip(*points, strict=True)
                ax.plot(x, y, marker="o", label=label)
        ax.set(xlabel="samples seen", ylabel=key, ylim=(0, 1), title=key)
        ax.axhline(
            0.8 if key == "val/rotation_valid" else 0.9, ls=":", c="grey", label="issue target"
        )
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("trainings", nargs="+", help="GLOB=LABEL of each training's runs")
    parser.add_argument("--json", type=Path, required=True)
    parser.add_argument("--png", type=Path)
    args = parser.parse_args()
    result = {}
    for item in args.trainings:
        pattern, sep, label = item.rpartition("=")
        if not sep:
            raise SystemExit(f"{item}: give GLOB=LABEL")
        result[label] = training_curves(pattern)
    atomic_write_json(args.json, result)
    if args.png:
        plot(result, args.png)
    for label, training in result.items():
        rot = training["curves"].get("val/rotation_valid") or [[0, None]]
        print(f"{label}: {training['samples_seen']:,} samples, last rotation validity {rot[-1][1]}")


if __name__ == "__main__":
    main()
