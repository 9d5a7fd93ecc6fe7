"""Rotation error of the opening vector r with and without the inference-time refinement.

On labelled test views (``datagen/generate.py stage=scenes``), the predictor sees the observed
cloud (as in RAHP) and returns every above-threshold candidate unfiltered; on the candidates
whose grasp point is an observed point carrying a rotation label (``masks[:, m_rotation] = 1``:
label transfer), the angle between the predicted r and the label r is measured modulo r ~ -r:

* ``rot_err_deg``: the 3-D angle (as ``val/rotation_angle_deg``: includes the effect of a wrong n);
* ``rot_err_about_n_deg``: the angle about the predicted n between r and the label r projected
  onto the plane of n (what a rotation about n can fix);
* ``within_30deg``: the fraction whose 3-D angle is below 30 deg (RAHP's opening tolerance).

Every setting runs on the same views, the same candidates and the same points (the refinement
changes r only). Also reports the median time the refinement adds per call.

    python bench/rotation_refinement.py --dataset outputs/rottest/dataset --views 16 --every 5 \
        [--checkpoint models/graspnet2_cpu.ckpt] [--threshold 0.05] [--sweep] \
        [--out outputs/bench/rotation.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch
from _machine import machine_info  # bench/_machine.py

from graspnet2.data.schema import LABEL_ROTATION, MASK_ROTATION, PointSource
from graspnet2.eval.rahp import iter_split
from graspnet2.inference import GraspPredictor
from graspnet2.inference.rotation import RotationRefineConfig

REPO = Path(__file__).resolve().parents[1]
log = logging.getLogger("bench.rotation_refinement")
_OBSERVED = (int(PointSource.GROUND), int(PointSource.OBSERVED))


def settings(sweep: bool = False) -> dict[str, dict]:
    """name -> PredictorConfig overrides of each measured setting."""
    base = RotationRefineConfig()
    out = {
        "network r (paper)": {"refine_rotation": False},
        "refined, +-45 deg": {
            "refine_rotation": True,
            "rotation": dataclasses.replace(base, window_deg=45.0),
        },
        "refined, +-90 deg (default)": {"refine_rotation": True, "rotation": base},
    }
    if sweep:
        variants = {
            "4096 points": {"max_points": 4096},
            "1536 points": {"max_points": 1536},
            "1024 points": {"max_points": 1024},
            "prior 0.05": {"prior_weight": 0.05},
            "prior 0.5": {"prior_weight": 0.5},
            "depth weight 0.2": {"depth_weight": 0.2},
            "band 5 mm": {"contact_band_m": 0.005},
            "step 7.5": {"step_deg": 7.5},
            "step 22.5": {"step_deg": 22.5},
            "no fine search": {"fine_search": False},
        }
        for name, change in variants.items():
            out[f"refined +-90 deg, {name}"] = {
                "refine_rotation": True,
                "rotation": dataclasses.replace(base, **change),
            }
    return out


def angle_mod_sign(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.abs(np.sum(a * b, axis=1)) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12
    )
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", action="append", required=True)
    parser.add_argument("--views", type=int, default=20, help="views per dataset")
    parser.add_argument(
        "--every", type=int, default=1, help="take every k-th view (1 per scene: 5)"
    )
    parser.add_argument("--checkpoint", default=str(REPO / "models" / "graspnet2_cpu.ckpt"))
    parser.add_argument("--threshold", type=float, default=0.05)
    parser.add_argument("--sweep", action="store_true", help="also the refinement's variants")
    parser.add_argument("--out", default=str(REPO / "outputs" / "bench" / "rotation.json"))
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO)
    torch.set_num_threads(1)
    load_before = os.getloadavg()

    predictors = {
        name: GraspPredictor.from_checkpoint(
            args.checkpoint,
            category_threshold=args.threshold,
            collision_check=False,
            nms=False,
            min_depth_m=None,
            **overrides,
        )
        for name, overrides in settings(args.sweep).items()
    }
    # one forward pass per view: the settings differ only after the network
    first = next(iter(predictors.values()))
    forward = first.run_network
    cache: dict[int, dict] = {}

    def cached(points_net: np.ndarray) -> dict:
        key = hash(points_net.tobytes())
        if key not in cache:
            cache.clear()
            cache[key] = forward(points_net)
        return cache[key]

    for predictor in predictors.values():
        predictor.run_network = cached  # type: ignore[method-assign]
    errors: dict[str, list[np.ndarray]] = {k: [] for k in predictors}
    about_n: dict[str, list[np.ndarray]] = {k: [] for k in predictors}
    rotation_ms: dict[str, list[float]] = {k: [] for k in predictors}
    approach_ms: dict[str, list[float]] = {k: [] for k in predictors}
    candidates: list[int] = []
    views = 0
    for dataset in args.dataset:
        for k, sample in enumerate(iter_split(dataset, "test", args.views * args.every)):
            if k % args.every:
                continue
            observed = np.isin(sample.point_source, _OBSERVED)
            rows = np.flatnonzero(observed)
            cloud = sample.points_world[rows].astype(np.float64)
            labelled = sample.masks[rows, MASK_ROTATION] > 0
            label_r = sample.labels[rows][:, LABEL_ROTATION].astype(np.float64)
            reference = None
            for name, predictor in predictors.items():
                grasps, timings = predictor.predict_timed(cloud)
                rotation_ms[name].append(timings.rotation_ms)
                approach_ms[name].append(timings.approach_ms)
                # the grasp point is an input point: find its row (exact coordinates)
                order = np.lexsort(grasps.points.T)
                if reference is None:
                    from scipy.spatial import cKDTree

                    dist, row = cKDTree(cloud).query(grasps.points, k=1)
                    assert np.all(dist < 1e-9)
                    reference = grasps.points[order]
                    hit = labelled[row]
                    candidates.append(int(hit.sum()))
                else:
                    assert np.array_equal(grasps.points[order], reference), name
                # the same candidates in every setting (same order: the score order)
                r = grasps.opening[hit]
                lr = label_r[row[hit]]
                n = grasps.approach[hit]
                errors[name].append(angle_mod_sign(r, lr))
                proj = lr - np.sum(lr * n, axis=1, keepdims=True) * n
                about_n[name].append(angle_mod_sign(r, proj))
            views += 1
            log.info("view %s: %d labelled candidates", sample.key, candidates[-1])

    result = {"views": views, "labelled_candidates": int(np.sum(candidates)), "settings": {}}
    for name in predictors:
        e = np.concatenate(errors[name]) if errors[name] else np.zeros(0)
        a = np.concatenate(about_n[name]) if about_n[name] else np.zeros(0)
        result["settings"][name] = {
            "rot_err_deg_mean": float(e.mean()) if len(e) else None,
            "rot_err_deg_median": float(np.median(e)) if len(e) else None,
            "rot_err_about_n_deg_mean": float(a.mean()) if len(a) else None,
            "within_30deg": float(np.mean(e < 30)) if len(e) else None,
            "rotation_ms_median": float(np.median(rotation_ms[name])),
            "approach_ms_median": float(np.median(approach_ms[name])),
        }
    result["machine"] = machine_info(load_before)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=1))


if __name__ == "__main__":
    main()
