"""Rotation validity and top-5 precision of a checkpoint with test-time symmetry averaging.

``PredictorConfig.symmetry_passes = k`` runs the network on the first k of
``nn.symmetries.SYMMETRIES`` (identity, half turn, the two quarter turns, then the same
four mirrored) and averages the outputs mapped back. This script reads, at the labelled points
of the experiment's split, what each k gives, as ``scripts/top5_breakdown.py`` reads one pass:
rotation validity (the share of labelled points whose opening falls in a valid bin) and the
precision of each view's 5 points ranked by P_category x rotation confidence:

    python scripts/symmetry_study.py models/graspnet2_cpu.ckpt --split test \\
        --json docs/figures/symmetry_study_test.json

One forward pass per transform and batch (the neighbourhoods are shared); minutes on two cores.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch

from graspnet2.data.schema import MASK_ROTATION
from graspnet2.lit.metrics import rotation_validity
from graspnet2.nn.symmetries import SYMMETRIES, merged_output
from graspnet2.siblings import load_sibling

_breakdown = load_sibling(__file__, "top5_breakdown")  # its experiment loader, counts, report

PASSES = (1, 2, 4, 8)
RANK_BY = "confidence"
#: the shipped checkpoint's calibrated category threshold: the points the planner grasps at
THRESHOLD = 0.05


def confident_validity(out: Any, batch: Any, threshold: float) -> tuple[int, int]:
    """(valid, counted) over the labelled rotation points whose P_category exceeds
    ``threshold``: the rotation validity of the grasps the planner would build."""
    valid, counted = rotation_validity(
        out.rotation_projected.float(), batch.labels, batch.rotation_bins, batch.num_rotation_bins
    )
    chosen = counted & (batch.masks[..., MASK_ROTATION] > 0) & (out.category_prob > threshold)
    return int(valid[chosen].sum()), int(chosen.sum())


def study(module: Any, loader: Any, batches: int) -> dict[str, Any]:
    """Per number of passes, the breakdown of ``batches`` batches (every pass of a batch is
    run once; k passes average the first k)."""
    parts: dict[int, list[dict[str, Any]]] = {k: [] for k in PASSES}
    confident = {k: [0, 0] for k in PASSES}
    transforms = list(SYMMETRIES[: max(PASSES)])
    with torch.no_grad():
        for i, batch in enumerate(loader):
            if i >= batches:
                break
            hood = getattr(batch, "neighbourhoods", None)
            outs = [
                module.net(batch.points @ A.T, neighbourhoods=hood)
                if hood is not None
                else module.net(batch.points @ A.T)
                for A in transforms
            ]
            for k in PASSES:
                out = outs[0] if k == 1 else merged_output(outs[:k], transforms[:k])
                parts[k].append(_breakdown.batch_counts(out, batch, RANK_BY))
                hits, count = confident_validity(out, batch, THRESHOLD)
                confident[k][0] += hits
                confident[k][1] += count
    report: dict[str, Any] = {}
    for k, counts in parts.items():
        summary = _breakdown.summarise(counts)
        report[str(k)] = {
            key: summary[key]
            for key in ("rotation_points", "rotation_valid", "top5_points", "top5_precision")
        }
        hits, count = confident[k]
        report[str(k)]["above_threshold"] = {
            "threshold": THRESHOLD,
            "rotation_points": count,
            "rotation_valid": hits / max(count, 1),
        }
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--batches", type=int, default=10**9, help="default: the whole split")
    parser.add_argument("--experiment", default="release")
    parser.add_argument("--output-dir", type=Path, default=Path("outputs"))
    parser.add_argument("--no-extra-roots", action="store_true")
    parser.add_argument("--override", action="append", default=[], help="train.py override")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    module, loader = _breakdown.load(args)
    report = {"checkpoint": str(args.checkpoint), "split": args.split, "rank_by": RANK_BY}
    report["passes"] = study(module, loader, args.batches)
    _breakdown.print_report(report, args.json)


if __name__ == "__main__":
    main()
