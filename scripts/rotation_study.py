"""What holds a checkpoint's rotation validity: the decoding, the head, or the labels.

Rotation validity (``lit.metrics.rotation_validity``) is the share of labelled points whose
predicted opening vector falls in one of the point's valid rotation bins. This study reads a
checkpoint's outputs at the labelled points of the experiment's splits and reports:

* ``head``: the head's own bin (the argmax of its logits), as the validation metric reads it;
* ``smoothed``: the argmax of the logits plus ``a`` x each neighbouring bin's (a wider bin);
* ``probe``: a new linear layer, and a small MLP, fitted on the backbone's FROZEN features at
  the training points (added to the head's logits, zero-initialised): what more a head could
  read from the same features;
* ``neighbour_labels``: at each labelled point of the dataset's test views, whether the bin
  its nearest labelled neighbour (within a radius) would pick, the middle of the neighbour's
  longest run of valid bins, is valid at the point: how smooth the labels are, the ceiling of a
  smooth predictor.

    python scripts/rotation_study.py models/graspnet2_cpu.ckpt \
        --json docs/figures/rotation_study.json

The data and model are those of ``--experiment`` (default release; ``--override KEY=VALUE`` of
train.py). Minutes on two cores: the forward passes dominate.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from graspnet2.data.manifest import load_manifest
from graspnet2.data.rotation_bins import bin_masks, bin_openings
from graspnet2.data.schema import LABEL_NORMAL, LABEL_ROTATION, MASK_ROTATION
from graspnet2.data.shards import iter_shard
from graspnet2.geometry.tangent import tangent_frames
from graspnet2.nn.heads import bin_centre_openings, tangent_frames_torch
from graspnet2.siblings import load_sibling

_breakdown = load_sibling(__file__, "top5_breakdown")  # its experiment loader and report writer
load, print_report = _breakdown.load, _breakdown.print_report

SMOOTHING = (0.25, 0.5, 1.0)
RADII_M = (0.002, 0.004, 0.008)


def collect(module: Any, loader: Any, batches: int, per_view: int, seed: int = 0) -> dict:
    """The head's input features, logits, predicted and label normals and valid-bin masks at
    (at most ``per_view``) labelled rotation points of each view of ``batches`` batches.
    """
    captured: dict[str, torch.Tensor] = {}
    hook = module.net.head.register_forward_hook(lambda m, i, o: captured.update(f=i[0]))
    rows: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("feat", "logits", "normal", "label_normal", "bits")
    }
    generator = torch.Generator().manual_seed(seed)
    k = 0
    with torch.no_grad():
        for b, batch in enumerate(loader):
            if b >= batches:
                break
            out = module.predict_step(batch, b)
            k = batch.num_rotation_bins
            keep = (batch.rotation_bins != 0) & (batch.masks[..., MASK_ROTATION] > 0)
            for v in range(keep.shape[0]):
                idx = keep[v].nonzero().squeeze(-1)
                if len(idx) > per_view:
                    idx = idx[torch.randperm(len(idx), generator=generator)[:per_view]]
                rows["feat"].append(captured["f"][v, idx].float())
                rows["logits"].append(out.rotation_bin_logits[v, idx].float())
                rows["normal"].append(out.normal[v, idx].float())
                rows["label_normal"].append(batch.labels[v, idx][:, LABEL_NORMAL].float())
                rows["bits"].append(batch.rotation_bins[v, idx])
    hook.remove()
    return {**{key: torch.cat(v) for key, v in rows.items()}, "k": int(k)}


def validity(data: dict, bins: torch.Tensor) -> float:
    """The share of points whose bin, placed about the PREDICTED normal as inference places
    it, falls in a valid bin of the point's label frame (the validation metric's rule)."""
    k = data["k"]
    r = bin_centre_openings(data["normal"], bins, k)
    e1, e2 = tangent_frames_torch(data["label_normal"])
    angle = torch.remainder(torch.atan2((r * e2).sum(-1), (r * e1).sum(-1)), math.pi)
    label_bin = (angle * k / math.pi).long().clamp(0, k - 1)
    return float(((data["bits"] >> label_bin) & 1).float().mean())


def smoothed(logits: torch.Tensor, a: float) -> torch.Tensor:
    """Logits plus ``a`` x each circular neighbour's: the argmax then favours wide valid runs."""
    return logits + a * (torch.roll(logits, 1, -1) + torch.roll(logits, -1, -1))


def fit_probe(train: dict, evals: dict[str, dict], hidden: list[int], epochs: int) -> dict:
    """A head on the frozen features (linear when ``hidden`` is empty), trained with BCE on
    the valid-bin targets as a correction to the head's logits; validity per epoch."""
    torch.manual_seed(0)
    k = train["k"]
    x, base = train["feat"], train["logits"]
    y = torch.stack([((train["bits"] >> j) & 1).float() for j in range(k)], -1)
    layers: list[nn.Module] = []
    width = x.shape[1]
    for h in hidden:
        layers += [nn.Linear(width, h), nn.BatchNorm1d(h), nn.ReLU(), nn.Dropout(0.3)]
        width = h
    last = nn.Linear(width, k)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    net = nn.Sequential(*layers, last)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    batch = 2048
    steps = epochs * (len(x) // batch + 1)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=1e-3, total_steps=steps)
    curve = []
    for _ in range(epochs):
        net.train()
        order = torch.randperm(len(x))
        for s in range(0, len(x), batch):
            i = order[s : s + batch]
            loss = nn.functional.binary_cross_entropy_with_logits(net(x[i]) + base[i], y[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
            schedule.step()
        net.eval()
        with torch.no_grad():
            curve.append(
                {
                    name: validity(d, (net(d["feat"]) + d["logits"]).argmax(-1))
                    for name, d in {"train": train, **evals}.items()
                }
            )
    return {"hidden": hidden, "epochs": epochs, "validity_per_epoch": curve}


def middle_of_longest_run(bits: int, k: int) -> int:
    """The bin in the middle of a mask's longest circular run of valid bins."""
    valid = [(bits >> j) & 1 for j in range(k)]
    best_start, best_len = int(np.argmax(valid)), 0
    for start in range(k):
        if valid[start] and not valid[(start - 1) % k]:
            length = 0
            while length < k and valid[(start + length) % k]:
                length += 1
            if length > best_len:
                best_start, best_len = start, length
    return (best_start + best_len // 2) % k


def view_neighbour_hits(sample: Any, k: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Per labelled point of a view: the distance to its nearest labelled neighbour and
    whether the neighbour's choice of bin is valid at the point (None: too few points)."""
    keep = np.nonzero(sample.masks[:, MASK_ROTATION] > 0)[0]
    if sample.rotation_mask is None or len(keep) < 10:
        return None
    labels = sample.labels[keep]
    rotations = int(sample.meta.get("num_rotations", 1))
    bits = np.asarray(
        bin_masks(
            labels[:, LABEL_NORMAL],
            labels[:, LABEL_ROTATION],
            sample.rotation_mask[keep],
            np.ones(len(keep), bool),
            rotations,
            k,
        )
    ).astype(np.int64)
    ok = bits != 0
    points, normals, bits = sample.points_world[keep][ok], labels[ok][:, LABEL_NORMAL], bits[ok]
    distance, index = cKDTree(points).query(points, k=2)
    choice = np.array([middle_of_longest_run(int(b), k) for b in bits])
    r = bin_openings(normals[index[:, 1]], choice[index[:, 1]], k)
    e1, e2 = tangent_frames(normals)
    angle = np.remainder(np.arctan2((r * e2).sum(-1), (r * e1).sum(-1)), math.pi)
    own_bin = np.clip((angle * k / math.pi).astype(int), 0, k - 1)
    return distance[:, 1], ((bits >> own_bin) & 1).astype(bool)


def neighbour_labels(root: Path, split: str, views: int, k: int) -> dict:
    """:func:`view_neighbour_hits` over the first ``views`` views of a dataset split."""
    distances, hits = [], []
    seen = 0
    for shard in load_manifest(root).shards.get(split, ()):
        for sample in iter_shard(shard.path):
            if seen >= views:
                break
            seen += 1
            result = view_neighbour_hits(sample, k)
            if result is not None:
                distances.append(result[0])
                hits.append(result[1])
    d, h = np.concatenate(distances), np.concatenate(hits)
    return {
        "root": str(root),
        "split": split,
        "views": seen,
        "valid_by_neighbour_within_m": {
            str(r): {"points": int((d <= r).sum()), "valid": float(h[d <= r].mean())}
            for r in RADII_M
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--experiment", default="release")
    parser.add_argument("--output-dir", type=Path, default=Path("outputs"))
    parser.add_argument("--no-extra-roots", action="store_true")
    parser.add_argument("--override", action="append", default=[], help="train.py override")
    parser.add_argument("--train-batches", type=int, default=300)
    parser.add_argument("--eval-batches", type=int, default=50)
    parser.add_argument("--per-view", type=int, default=400)
    parser.add_argument("--probe-epochs", type=int, default=6)
    parser.add_argument("--label-views", type=int, default=100)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    t0 = time.perf_counter()
    data = {}
    batches = {"train": args.train_batches, "val": args.eval_batches, "test": args.eval_batches}
    for split, count in batches.items():  # the training stream keeps its augmentation
        module, loader = load(argparse.Namespace(**{**vars(args), "split": split}))
        data[split] = collect(module, loader, count, args.per_view)
    k = data["val"]["k"]
    report: dict[str, Any] = {
        "checkpoint": str(args.checkpoint),
        "points": {s: len(d["bits"]) for s, d in data.items()},
        "head": {s: validity(d, d["logits"].argmax(-1)) for s, d in data.items()},
        "smoothed": {
            str(a): {s: validity(d, smoothed(d["logits"], a).argmax(-1)) for s, d in data.items()}
            for a in SMOOTHING
        },
    }
    evals = {"val": data["val"], "test": data["test"]}
    report["probe"] = [
        fit_probe(data["train"], evals, hidden, args.probe_epochs) for hidden in ([], [256, 256])
    ]
    root = args.output_dir / "urdf" / "dataset"
    report["neighbour_labels"] = neighbour_labels(root, "test", args.label_views, k)
    report["seconds"] = time.perf_counter() - t0
    print_report(report, args.json)


if __name__ == "__main__":
    main()
