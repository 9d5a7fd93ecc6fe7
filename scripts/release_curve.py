"""The release training's curves over all its sessions: one JSON and one figure.

The release model trains over several sessions (``conf/experiment/release.yaml``), each
resuming the last one's ``last.ckpt`` in a new run folder. This joins their metrics.csv files
by global step (a later session's row replaces an earlier one's at the same step) and plots the
validation grasp metrics against samples seen (step x batch size), with the training loss.
It also ranks the runs' saved checkpoints (``epochNNN-stepNNNNNN.ckpt``, the top-k of each
session) by the validation top-5 precision logged just before each was saved: the release
checkpoint is chosen by that grasp metric, never by the loss (``best_checkpoints`` in the JSON).

    python scripts/release_curve.py [--runs 'outputs/release/runs/*'] \
        [--json docs/figures/release_curve.json] [--png docs/figures/release_curve.png]
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

VAL_KEYS = (
    "val/top5_precision",
    "val/rotation_valid",
    "val/normal_angle_deg",
    # the 5 points ranked as rank_by=confidence ranks grasps (logged from aee7460 on)
    "val/top5_precision_by_confidence",
)


def joined_rows(runs: list[Path]) -> tuple[dict[str, dict[int, float]], int]:
    """``{metric: {step: value}}`` over the runs in time order, and the batch size."""
    series: dict[str, dict[int, float]] = {k: {} for k in (*VAL_KEYS, "train/loss")}
    batch = 0
    for run in sorted(runs):
        found = list(run.glob("csv/*/metrics.csv"))
        if not found:
            continue
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        batch = int(cfg["data"]["config"]["batch_size"])
        # a run resumed in its own folder (ckpt_path=last) logs each segment to the next
        # csv/version_N: all of them, in order, so that a later segment's row wins
        for metrics in sorted(found, key=_version):
            for row in csv.DictReader(metrics.open()):
                for key, values in series.items():
                    if row.get(key):
                        values[int(row["step"])] = float(row[key])
    return series, batch


def _version(metrics: Path) -> tuple[int, str]:
    """Sort key of ``csv/version_N/metrics.csv``: N as a number (version_10 after version_9)."""
    name = metrics.parent.name
    digits = name.removeprefix("version_")
    return (int(digits) if digits.isdigit() else -1, name)


def monitored_metric(runs: list[Path]) -> str:
    """The metric the newest run chose its checkpoints by (``callbacks.model_checkpoint.
    monitor`` in its config.yaml; val/top5_precision, the older default, where it is absent).
    """
    for run in sorted(runs, reverse=True):
        cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
        monitor = ((cfg.get("callbacks") or {}).get("model_checkpoint") or {}).get("monitor")
        if monitor:
            return str(monitor)
    return "val/top5_precision"


def ranked_checkpoints(runs: list[Path], top5: dict[int, float]) -> list[dict[str, Any]]:
    """The runs' ``epoch*-step*.ckpt`` files, best ``top5`` (the monitored top-5 series) first:
    a file saved at step S carries the validation logged at global step S - 1.
    """
    found: list[tuple[float, int, str]] = []
    for run in runs:
        for path in run.glob("checkpoints/epoch*-step*.ckpt"):
            step = int(path.stem.split("step")[-1])
            if step - 1 in top5:
                found.append((top5[step - 1], step, str(path)))
    found.sort(reverse=True)
    return [{"path": path, "step": step, "top5": value} for value, step, path in found]


def main() -> None:
    """Write the joined curves as JSON and plot them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="outputs/release/runs/*")
    parser.add_argument("--json", type=Path, default=Path("docs/figures/release_curve.json"))
    parser.add_argument("--png", type=Path, default=Path("docs/figures/release_curve.png"))
    parser.add_argument("--title", default="release training")
    parser.add_argument("--views", default="100 batches of 4 views", help="the validation set")
    args = parser.parse_args()
    runs = [Path(p) for p in glob.glob(args.runs) if Path(p, "config.yaml").is_file()]
    series, batch = joined_rows(runs)
    if not batch:
        raise SystemExit(f"no run with metrics under {args.runs}")
    curves = {
        key: [((step + 1) * batch, value) for step, value in sorted(values.items())]
        for key, values in series.items()
    }
    last = max((s for c in curves.values() for s, _ in c), default=0)
    monitor = monitored_metric(runs)
    best = ranked_checkpoints(runs, series.get(monitor) or series["val/top5_precision"])
    summary = {"batch_size": batch, "samples_seen": last, "runs": sorted(map(str, runs))}
    summary["checkpoints_ranked_by"] = monitor
    summary["best_checkpoints"] = best[:5]
    args.json.write_text(json.dumps({**summary, "curves": curves}, indent=1) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (grasp, loss) = plt.subplots(1, 2, figsize=(11, 4))
    for key in ("val/top5_precision", "val/top5_precision_by_confidence", "val/rotation_valid"):
        if curves[key]:
            x, y = zip(*curves[key], strict=True)
            grasp.plot(x, y, marker="o", label=key)
    title = f"validation ({args.views})"
    grasp.set(xlabel="samples seen", ylabel="share", ylim=(0, 1), title=title)
    grasp.axhline(0.9, ls=":", c="grey", label="top-5 target 0.9")
    grasp.axhline(0.8, ls="--", c="grey", label="rotation target 0.8")
    grasp.legend(fontsize=8)
    if curves["train/loss"]:
        x, y = (np.asarray(v) for v in zip(*curves["train/loss"], strict=True))
        window = max(1, len(y) // 50)  # a running mean: single batches of 4 are noisy
        smooth = np.convolve(y, np.ones(window) / window, mode="valid")
        loss.plot(x[window - 1 :], smooth)
    loss.set(xlabel="samples seen", ylabel="train/loss (running mean)", title="training loss")
    fig.suptitle(f"{args.title}: {last:,} samples seen")
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
