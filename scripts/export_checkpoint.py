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

from graspnet2.atomic import atomic_open
from graspnet2.exceptions import Graspnet2Error
from graspnet2.inference.checkpoint import load_checkpoint_file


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
    parser.add_argument(
        "--precision",
        type=float,
        help="with --calibration: the threshold at this pooled precision instead of RAHP's "
        "target (one of calibration.json's thresholds_at_precision, e.g. 0.9)",
    )
    parser.add_argument("--category-threshold", type=float, help="set the default threshold")
    args = parser.parse_args()
    try:
        export(args)
    except (Graspnet2Error, OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"export_checkpoint: {exc}") from None


def _read_json(path: Path | None, what: str) -> dict | None:
    if path is None:
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{what} {path} is not readable JSON: {exc}") from exc


def _calibrated_threshold(calibration: dict | None, precision: float | None) -> float | None:
    """calibration.json's threshold at RAHP's target, or at ``precision`` (None: not reached)."""
    if not calibration:
        if precision is not None:
            raise ValueError("--precision needs --calibration")
        return None
    if precision is None:
        value = calibration.get("category_threshold")
    else:
        table = calibration.get("thresholds_at_precision") or {}
        match = [v for k, v in table.items() if abs(float(k) - precision) < 1e-9]
        if not match:
            raise ValueError(
                f"--precision {precision}: calibration.json has thresholds at "
                f"{sorted(table)} only (an evaluate.py run of before thresholds_at_precision?)"
            )
        value = match[0]
    return None if value is None else float(value)


def export(args: argparse.Namespace) -> None:
    # the weights_only loader names a file that is not a checkpoint (and never runs its code)
    ckpt = load_checkpoint_file(args.checkpoint)
    config_path = args.checkpoint.parent.parent / "config.yaml"
    if not config_path.is_file():
        raise ValueError(
            f"{config_path} not found: export a checkpoint of a train.py run "
            "(RUN_DIR/checkpoints/NAME.ckpt next to RUN_DIR/config.yaml)"
        )
    run_config = yaml.safe_load(config_path.read_text())
    hp = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    if not isinstance(hp, dict) or "net_config" not in hp:
        raise ValueError(
            f"{args.checkpoint} has no hyper_parameters['net_config']: not a train.py run"
        )
    plain = {
        "net_config": hp["net_config"],
        "preprocess": run_config["data"]["config"]["preprocess"],
        "gripper": run_config["gripper"],
        "category_threshold": float(hp["category_threshold"]),
        "loss": dataclasses.asdict(hp["loss"])
        if dataclasses.is_dataclass(hp["loss"])
        else hp["loss"],
    }
    calibration = _read_json(args.calibration, "--calibration")
    calibrated = _calibrated_threshold(calibration, args.precision)
    if calibrated is not None:
        plain["category_threshold"] = calibrated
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
            "metrics": _read_json(args.metrics, "--metrics"),
            "calibration": calibration,
        },
    }
    # atomically: an interrupted export never leaves a half-written file over models/NAME.ckpt
    with atomic_open(args.out, "wb") as handle:
        torch.save(release, handle)
    torch.load(args.out, weights_only=True)  # the release must load safely
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
