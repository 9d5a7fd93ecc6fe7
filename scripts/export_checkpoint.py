"""Slim a training checkpoint into a self-contained release file (weights + configs, no optimiser).

    python scripts/export_checkpoint.py RUN_DIR/checkpoints/last.ckpt models/NAME.ckpt

Keeps the network weights (``state_dict``, ``net.`` prefix) and, as plain values that load with
``torch.load(weights_only=True)``, the network config, the training preprocessing and gripper
(from the run's config.yaml) and provenance: what ``GraspPredictor.from_checkpoint`` needs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import torch
import yaml


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--metrics", type=Path, help="optional JSON of validation metrics to embed")
    parser.add_argument(
        "--calibration",
        type=Path,
        help="calibration.json of an evaluate.py run: its category_threshold (RAHP at 99 %% "
        "precision) becomes the release's default threshold",
    )
    parser.add_argument("--category-threshold", type=float, help="set the default threshold")
    args = parser.parse_args()
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    run_config = yaml.safe_load((args.checkpoint.parent.parent / "config.yaml").read_text())
    hp = ckpt["hyper_parameters"]
    plain = {
        "net_config": hp["net_config"],
        "preprocess": run_config["data"]["config"]["preprocess"],
        "gripper": run_config["gripper"],
        "category_threshold": float(hp["category_threshold"]),
        "loss": dataclasses.asdict(hp["loss"])
        if dataclasses.is_dataclass(hp["loss"])
        else hp["loss"],
    }
    calibration = json.loads(args.calibration.read_text()) if args.calibration else None
    if calibration and calibration.get("category_threshold") is not None:
        plain["category_threshold"] = float(calibration["category_threshold"])
    elif calibration:
        print(
            f"{args.calibration}: the target precision was never reached; keeping threshold "
            f"{plain['category_threshold']}"
        )
    if args.category_threshold is not None:
        plain["category_threshold"] = float(args.category_threshold)
    for value in plain["preprocess"], run_config["gripper"]:
        value.pop("_target_", None)
    release = {
        "state_dict": {k: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")},
        "hyper_parameters": plain,
        "graspnet2": {
            "source_checkpoint": str(args.checkpoint),
            "epoch": int(ckpt.get("epoch", -1)),
            "global_step": int(ckpt.get("global_step", -1)),
            "data_root": run_config["data"]["config"]["root"],
            "optimizer": run_config["lit"]["optimizer"],
            "metrics": json.loads(args.metrics.read_text()) if args.metrics else None,
            "calibration": calibration,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(release, args.out)
    torch.load(args.out, weights_only=True)  # the release must load safely
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
