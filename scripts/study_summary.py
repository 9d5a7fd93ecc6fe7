"""Summarise the equal-budget study of scripts/budget_study.sh: one JSON and one figure.

For each training run of ``OUTPUT_DIR/study/multiruns/*/*`` (its config.yaml says the head and
the points per cloud): samples seen, wall time, median samples/s, the validation curve of
val/top5_precision and val/rotation_valid, the test metrics of its best checkpoint, and the
clutter rounds of ``OUTPUT_DIR/study_clutter/<run>/`` where they exist.

    python scripts/study_summary.py [--output-dir outputs] [--json docs/figures/study_summary.json]
        [--png docs/figures/study_curves.png]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import yaml

TEST_KEYS = (
    "test/top5_precision",
    "test/rotation_valid",
    "test/rotation_angle_deg",
    "test/normal_angle_deg",
    "test/category_precision",
    "test/category_recall",
)


def _floats(rows: list[dict], key: str) -> list[tuple[int, float]]:
    return [(int(r["step"]), float(r[key])) for r in rows if r.get(key)]


def run_summary(run: Path, output_dir: Path) -> dict:
    """The study figures of one training run folder."""
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    rows = list(csv.DictReader(next(run.glob("csv/*/metrics.csv")).open()))
    head = cfg["model"].get("head") or {}
    bins = head.get("rotation_bins")
    seen = [r for r in rows if r.get("train/samples")]
    speeds = [
        float(r["train/device/samples_per_sec"])
        for r in seen
        if r.get("train/device/samples_per_sec")
    ]
    test = {k: float(v) for r in rows for k, v in r.items() if k in TEST_KEYS and v}
    summary = {
        "run": str(run.relative_to(output_dir)),
        "head": f"{bins} rotation bins" if bins else "regressed r (paper)",
        "num_points": cfg["data"]["config"]["preprocess"]["num_points"],
        "samples": int(seen[-1]["train/samples"]) if seen else 0,
        "train_seconds": float(seen[-1]["train/time"]) if seen else 0.0,
        "samples_per_sec_median": float(np.median(speeds)) if speeds else float("nan"),
        "val_top5_precision": _floats(rows, "val/top5_precision"),
        "val_rotation_valid": _floats(rows, "val/rotation_valid"),
        "test": test,
    }
    # budget_study.sh names each clutter folder by the run's path with "/" as "_"
    found = sorted(
        (output_dir / "study_clutter").glob(f"*{run.parent.name}_{run.name}/clutter.json")
    )
    if found:
        novel = json.loads(found[-1].read_text())["sets"]["novel"]
        summary["clutter_novel"] = {
            k: novel[k] for k in ("rounds", "attempts", "success_rate", "completion_rate")
        }
    return summary


def plot(runs: list[dict], path: Path) -> None:
    """Validation top-5 precision and rotation validity against samples seen, per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for run in runs:
        label = f"{run['head']}, {run['num_points']} points"
        for ax, key in zip(axes, ("val_top5_precision", "val_rotation_valid"), strict=True):
            steps, values = zip(*run[key], strict=True) if run[key] else ((), ())
            ax.plot(np.array(steps) * 4, values, marker="o", label=label)
    for ax, title in zip(axes, ("top-5 precision (val)", "rotation validity (val)"), strict=True):
        ax.set_xlabel("training samples seen")
        ax.set_title(title)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--output-dir", type=Path, default=Path("outputs"))
    parser.add_argument("--json", type=Path, default=Path("docs/figures/study_summary.json"))
    parser.add_argument("--png", type=Path, default=Path("docs/figures/study_curves.png"))
    args = parser.parse_args()
    runs = [
        run_summary(run, args.output_dir)
        for run in sorted(args.output_dir.glob("study/multiruns/*/*"))
        if (run / "config.yaml").is_file()
    ]
    args.json.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
    plot(runs, args.png)
    for run in runs:
        print(
            f"{run['head']:>22} {run['num_points']:>5} pts: {run['samples']} samples, "
            f"{run['samples_per_sec_median']:.2f}/s, test {run['test']}, "
            f"clutter {run.get('clutter_novel')}"
        )


if __name__ == "__main__":
    main()
