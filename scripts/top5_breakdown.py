"""Where a checkpoint's top-5 precision is lost: category, approach or rotation.

``val/top5_precision`` (graspnet2.lit.metrics.top_k_precision) counts one of a view's 5 most
confident labelled points as right when three things hold: its label is positive, the
predicted approach is within 30 degrees of the label's, and the predicted opening vector lies
in a valid rotation bin. This script splits the metric into those three shares, and the
rotation misses by how far they land from a valid bin (one bin off lands 7.5 degrees from
its edge) and by how many of the point's bins are valid:

    python scripts/top5_breakdown.py models/graspnet2_cpu.ckpt --split val --batches 25 \\
        --json docs/figures/top5_breakdown.json

``--rank-by score`` or ``confidence`` picks the 5 points as ``PredictorConfig.rank_by``
orders the planner's grasps (default: P_category, the checkpoint metric's order);
``top5_precision_by`` in the report gives the precision under each of the three.

The data and model are those of ``--experiment`` (default release: the corpus under
``paths.output_dir``, the YCB set left out with ``--no-extra-roots``; ``--override KEY=VALUE``
of train.py, e.g. ``data.config.root=DIR`` for another dataset).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_NORMAL,
    LABEL_ROTATION,
    MASK_CATEGORY,
    MASK_ROTATION,
)
from graspnet2.lit.metrics import (
    TOP_K,
    TOP_K_MAX_NORMAL_DEG,
    normal_angle_deg,
    point_rankings,
    rotation_angle_deg,
    rotation_validity,
)
from graspnet2.nn.heads import tangent_frames_torch

#: the orders of PredictorConfig.rank_by that this script can judge ("product" needs no new
#: study: it is score x category_prob)
RANKINGS = ("category_prob", "score", "confidence")

#: edges (degrees) of the distance-to-a-valid-bin histogram of rotation misses
MISS_EDGES_DEG = (0.0, 5.0, 10.0, 15.0, 30.0, 90.01)


def distance_to_valid_bins_deg(angle: torch.Tensor, bits: torch.Tensor, k: int) -> torch.Tensor:
    """Degrees from each opening angle (radians in [0, pi)) to the nearest valid bin of its
    K-bit mask, circular over the half-turn (0 inside a valid bin; inf with no valid bin)."""
    best = torch.full_like(angle, math.inf)
    for j in range(k):
        lo, hi = j * math.pi / k, (j + 1) * math.pi / k
        below = torch.minimum(lo - angle, angle + math.pi - hi)  # ahead of the bin, or round
        above = torch.minimum(angle - hi, lo + math.pi - angle)
        d = torch.where(angle < lo, below, torch.where(angle >= hi, above, torch.zeros_like(angle)))
        best = torch.where(((bits >> j) & 1) > 0, torch.minimum(best, d), best)
    return torch.rad2deg(best)


def opening_angles(rotation: torch.Tensor, label_normal: torch.Tensor) -> torch.Tensor:
    """Angle (radians in [0, pi)) of opening vectors in the tangent frame of the label normal,
    the frame the bin targets are measured in."""
    e1, e2 = tangent_frames_torch(label_normal)
    angle = torch.atan2((rotation * e2).sum(-1), (rotation * e1).sum(-1))
    return torch.remainder(angle, math.pi)


def ranking(out: Any, rank_by: str) -> torch.Tensor:
    """(B, N) what orders the points, as ``PredictorConfig.rank_by`` orders grasps: P_category
    (the checkpoint metric's order), the score, or P_category x the rotation confidence."""
    return point_rankings(out)[rank_by]


def batch_counts(out: Any, batch: Any, rank_by: str = "category_prob") -> dict[str, Any]:
    """The top-5 shares' numerators and the rotation points' details of one batch."""
    labels, masks, bits, k = batch.labels, batch.masks, batch.rotation_bins, batch.num_rotation_bins
    key = ranking(out, rank_by)
    supervised = masks[..., MASK_CATEGORY] > 0.5
    top = torch.where(supervised, key, torch.full_like(key, -1.0)).topk(TOP_K, dim=-1).indices
    rotation = out.rotation_projected.float()
    positive = labels[..., LABEL_CATEGORY] > 0.5
    approach = (
        normal_angle_deg(out.normal.float(), labels[..., LABEL_NORMAL]) <= TOP_K_MAX_NORMAL_DEG
    )
    valid, counted = rotation_validity(rotation, labels, bits, k)
    valid = valid > 0.5
    chosen = supervised.gather(-1, top)

    def at(mask: torch.Tensor) -> torch.Tensor:  # the mask at the chosen (top-5) points
        return mask.gather(-1, top) & chosen

    rot = counted & (masks[..., MASK_ROTATION] > 0)
    angles = opening_angles(rotation, labels[..., LABEL_NORMAL])
    # the head's bin read in the LABEL normal's frame (where its training target is): apart
    # from rotation_valid, this leaves out the drift a wrong predicted normal gives the frame
    # that inference places the bin centre in
    head_bin = out.rotation_bin_logits.argmax(-1) if out.rotation_bin_logits is not None else None
    head_valid = valid if head_bin is None else ((bits >> head_bin) & 1) > 0
    return {
        "head_bin_valid": head_valid[rot].numpy(),
        "top": int(chosen.sum()),
        "positive": int(at(positive).sum()),
        "approach": int(at(positive & approach).sum()),
        "right": int(at(positive & approach & valid).sum()),
        "valid": valid[rot].numpy(),
        "miss_deg": distance_to_valid_bins_deg(angles, bits, k)[rot].numpy(),
        "to_label_deg": rotation_angle_deg(rotation, labels[..., LABEL_ROTATION])[rot].numpy(),
        "valid_bins": sum(((bits >> j) & 1) for j in range(k))[rot].numpy(),
    }


def summarise(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The breakdown of the batches' counts (shares of the top-5 points, of rotation points)."""
    top = sum(p["top"] for p in parts)
    valid, miss, to_label, nbins = (
        np.concatenate([p[key] for p in parts])
        for key in ("valid", "miss_deg", "to_label_deg", "valid_bins")
    )
    misses = miss[~valid]
    edges = MISS_EDGES_DEG
    by_bins = Counter(int(b) for b in nbins)
    return {
        "top5_points": top,
        "top5_positive": sum(p["positive"] for p in parts) / top,
        "top5_positive_and_approach": sum(p["approach"] for p in parts) / top,
        "top5_precision": sum(p["right"] for p in parts) / top,
        "rotation_points": int(valid.size),
        "rotation_valid": float(valid.mean()),
        "rotation_valid_in_label_frame": float(
            np.concatenate([p["head_bin_valid"] for p in parts]).mean()
        ),
        "misses_by_distance_to_a_valid_bin_deg": {
            f"{a:g}-{b:g}": float(((misses >= a) & (misses < b)).mean())
            for a, b in itertools.pairwise(edges)
        },
        "valid_by_number_of_valid_bins": {
            n: {"points": c, "valid": float(valid[nbins == n].mean())}
            for n, c in sorted(by_bins.items())
        },
        "to_label_r_within_deg": {
            t: float((to_label <= t).mean()) for t in (7.5, 15.0, 22.5, 30.0)
        },
    }


def load(args: argparse.Namespace) -> tuple[Any, Any]:
    """The checkpoint's network in the experiment's module, and the split's dataloader."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from graspnet2.pipelines.train import build_module, load_initial_weights, neighbourhood_plan

    overrides = [f"+experiment={args.experiment}", "data.config.num_workers=0"]
    overrides += [f"paths.output_dir={args.output_dir.resolve()}"]
    overrides += ["data.config.extra_roots=[]"] if args.no_extra_roots else []
    overrides += args.override
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base=None):
        cfg = compose("train", overrides=overrides)
    module = build_module(cfg)
    load_initial_weights(module, args.checkpoint)
    module.eval()
    plan = neighbourhood_plan(cfg, module)
    datamodule = instantiate(cfg.data, _partial_=True)(
        **({} if plan is None else {"neighbourhoods": plan})
    )
    datamodule.setup("validate" if args.split == "val" else "test")
    return module, datamodule.dataloader(args.split)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--batches", type=int, default=25)
    parser.add_argument("--experiment", default="release")
    parser.add_argument("--output-dir", type=Path, default=Path("outputs"))
    parser.add_argument("--no-extra-roots", action="store_true")
    parser.add_argument("--override", action="append", default=[], help="train.py override")
    parser.add_argument("--json", type=Path)
    parser.add_argument(
        "--rank-by", default="category_prob", choices=RANKINGS, help="what picks the 5 points"
    )
    args = parser.parse_args()
    module, loader = load(args)
    parts: dict[str, list[dict[str, Any]]] = {rank: [] for rank in RANKINGS}
    with torch.no_grad():
        for i, batch in enumerate(loader):
            if i >= args.batches:
                break
            out = module.predict_step(batch, i)  # one forward pass serves every ranking
            for rank, counts in parts.items():
                counts.append(batch_counts(out, batch, rank))
    chosen = parts[args.rank_by]
    report = {"checkpoint": str(args.checkpoint), "split": args.split, "batches": len(chosen)}
    report["rank_by"] = args.rank_by
    report |= summarise(chosen)
    report["top5_precision_by"] = {r: summarise(p)["top5_precision"] for r, p in parts.items()}
    print_report(report, args.json)


def print_report(report: dict[str, Any], path: Path | None) -> None:
    """Print a study's report as JSON and write it to ``path`` when given."""
    text = json.dumps(report, indent=1)
    print(text)
    if path:
        path.write_text(text)


if __name__ == "__main__":
    main()
