"""Training throughput as train.py runs it: DataLoader workers, collate, the step.

Writes outputs/bench/train_pipeline.json: samples per second of the training loop over a
synthetic scene dataset (shards read, preprocessed and collated by ``SceneDataModule``, the
multi-mask loss, SGD) at batch 8 x 8192 points, for the fast path (neighbourhoods computed in the
DataLoader workers, fast training path, glibc keeping freed memory) and the reference (the first
training code), at several worker counts. Configurations run one after another, alternating
fast and reference, ``--repeats`` times; the medians are over all measured batches.

    python bench/train_pipeline.py [--workers 0,1,2] [--batches 6] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _machine import machine_info  # bench/_machine.py

from graspnet2 import runtime
from graspnet2.data.datamodule import SceneDataConfig, SceneDataModule
from graspnet2.data.synthetic import write_synthetic_dataset
from graspnet2.data.transforms import PreprocessConfig
from graspnet2.lit import GraspLitModule
from graspnet2.nn import GraspNet, GraspNetConfig, train_ops

REPO = Path(__file__).resolve().parents[1]


def measure(root: Path, config: GraspNetConfig, fast: bool, workers: int, batches: int) -> list:
    """Seconds per batch of ``batches`` training batches after two warm-up batches."""
    runtime.retain_freed_memory(fast)
    torch.manual_seed(0)
    net = GraspNet(config)
    module = GraspLitModule(net).train()
    opt = torch.optim.SGD(net.parameters(), lr=1e-4, momentum=0.9, weight_decay=2e-5)
    data = SceneDataModule(
        SceneDataConfig(
            root=root,
            batch_size=8,
            num_workers=workers,
            shuffle_buffer=8,
            preprocess=PreprocessConfig(num_points=8192),
        ),
        neighbourhoods=net.neighbourhood_plan if fast else None,
    )
    times = []
    with train_ops.use_train_path("fast" if fast else "reference"):
        t0 = time.perf_counter()
        for i, batch in enumerate(data.train_dataloader()):
            loss = module.model_step(batch)[1].total
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            t1 = time.perf_counter()
            if i >= 2:
                times.append(t1 - t0)
            t0 = t1
            if len(times) == batches:
                break
    return times


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "--workers", type=lambda v: [int(w) for w in v.split(",")], default=[0, 1, 2]
    )
    parser.add_argument("--batches", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--config", type=Path, default=REPO / "conf" / "model" / "paper.yaml")
    parser.add_argument(
        "--out", type=Path, default=REPO / "outputs" / "bench" / "train_pipeline.json"
    )
    args = parser.parse_args()
    load_before = os.getloadavg()
    config = GraspNetConfig.from_yaml(args.config)
    samples = 8 * (args.batches + 2)
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        write_synthetic_dataset(
            tmp,
            scenes={"train": samples // 2, "val": 1, "test": 1},
            num_points=9000,
            scenes_per_shard=max(1, samples // 8),
        )
        for _ in range(args.repeats):
            for workers in args.workers:
                for fast in (False, True):
                    key = f"{'fast' if fast else 'reference'}_workers_{workers}"
                    times.setdefault(key, []).extend(
                        measure(Path(tmp), config, fast, workers, args.batches)
                    )
                    print(key, f"{8 / np.median(times[key]):.2f} samples/s", flush=True)
    runtime.retain_freed_memory(True)
    rates = {k: 8 / float(np.median(v)) for k, v in times.items()}
    best_ref = max((k for k in rates if k.startswith("reference")), key=rates.get)
    best_fast = max((k for k in rates if k.startswith("fast")), key=rates.get)
    result = {
        "machine": machine_info(load_before),
        "torch_threads": torch.get_num_threads(),
        "batch": 8,
        "points": 8192,
        "samples_per_s": rates,
        "best_reference": best_ref,
        "best_fast": best_fast,
        "speedup_best_vs_best": rates[best_fast] / rates[best_ref],
        "batches_measured": {k: len(v) for k, v in times.items()},
    }
    result["machine"]["loadavg_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
