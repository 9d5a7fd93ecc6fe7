"""Benchmark of grasp prediction: end-to-end latency per stage at 8192 / 50k / 300k input points.

Writes outputs/bench/inference.json with, for each input size and pipeline, the median (and
p10 / p90 of the total) over ``--runs`` calls of ``GraspPredictor.predict_timed``:

* ``preprocess_ms``: validation, centring, scaling, resampling to 8192 points;
* ``network_ms``: the forward pass;
* ``approach_ms``: thresholding, the geometry k-d tree, the normal and opening-vector
  refinements and eq. 4 (``rotation_ms``: the opening-vector refinement alone);
* ``selection_ms``: collision filter, NMS, width and the GraspSet;

for two pipelines measured in the same run on the same clouds:

* ``fast``: the defaults (graspnet2.nn fast CPU ops, the k-d tree box queries of
  geometry/approach.py) with one network pass (``symmetry_passes=1``, as every pipeline here
  but the next);
* ``default_2_passes``: the defaults as shipped, the network averaged with its answer for the
  half-turned cloud (``symmetry_passes=2``, nn/symmetries.py), and ``four_4_passes``
  over the tote's four turns, to show that cost;
* ``fast_no_rotation_refinement``: the defaults without the opening-vector refinement
  (``refine_rotation=False``), to show its cost;
* ``fast_geometry8192`` (inputs above 8192 points): the same with eq. 4, the collision test and
  the width on 8192 of the input points (``geometry_max_points=8192``) instead of 16384;
* ``baseline``: the plain pure-torch pipeline: ``pointnet2_ops.use_impl("torch")`` (loop FPS,
  cdist + topk) and the dense all-pairs geometry (``geometry_method="dense"``: every grasp
  against every geometry point).

All run the CLI's selection (collision filter and NMS on) and take turns call by call, so that
load from other processes on the shared machine hits them alike. The network is
conf/model/paper.yaml with random weights unless ``--checkpoint`` is given: its latency does not
depend on the weights.
With random weights the category probabilities are meaningless, so the threshold is set per
cloud to pass ``--grasp-fraction`` of the points (then at most ``max_candidates`` = 1024 go
through eq. 4), which is what the eq. 4 and selection times depend on. The clouds come from one
rendered scene (boxes and cylinders on the ground, a 1024 x 768 depth camera at 0.6 m, cropped to
|x|, |y| < 0.2 m by cloud_from_depth), subsampled to each size. ``depth_to_cloud`` times
cloud_from_depth on a 640 x 480 image of the same scene.

``wide_clouds`` (last, pinned to one CPU core, one torch thread): the same scene as a planner
sees it at three widths, with the shipped checkpoint (``--wide-checkpoint``) so that the number
of candidates is the model's: the training window (|x|, |y| < 0.1 m, one window: the baseline),
the 0.4 m depth crop and a 1 m table (the crop plus ground at the cloud's own spacing out to
+-0.5 m). Each is read as ground, objects and network windows (inference/workspace.py); the
issue's target is a planner call within 0.5 s on one core for the 0.4 m cloud.

    python bench/inference.py [--checkpoint CKPT] [--runs 20] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from _machine import machine_info  # bench/_machine.py

from graspnet2.geometry.camera import CameraIntrinsics, camera_pose_on_sphere
from graspnet2.inference import DepthInputConfig, GraspPredictor, PredictorConfig, cloud_from_depth
from graspnet2.nn import GraspNet, GraspNetConfig, count_parameters
from graspnet2.nn import pointnet2_ops as ops
from graspnet2.sim.render import make_renderer

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench" / "inference.json"
STAGES = ("preprocess_ms", "network_ms", "approach_ms", "rotation_ms", "selection_ms", "total_ms")
log = logging.getLogger("bench.inference")


def make_scene(rng: np.random.Generator, num_objects: int = 8) -> list:
    """Boxes and cylinders standing on the ground inside the 0.2 m tote region."""
    scene = []
    for _ in range(num_objects):
        size = rng.uniform([0.03, 0.03, 0.03], [0.07, 0.08, 0.12])
        if rng.random() < 0.5:
            mesh = trimesh.creation.box(extents=size)
        else:
            mesh = trimesh.creation.cylinder(radius=0.5 * size[0], height=size[2])
        T = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1])
        T[:3, 3] = [*rng.uniform(-0.08, 0.08, 2), 0.5 * size[2]]
        scene.append((mesh, T))
    return scene


def timed_median(fn, runs: int) -> float:
    """Median wall-clock milliseconds of ``fn()``."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def measure(pipelines: dict[str, tuple], cloud: np.ndarray, runs: int) -> dict[str, dict]:
    """Stage medians of each pipeline over ``runs`` calls, after two warm-up calls each.

    The pipelines ``name -> (predictor, ops impl, torch threads)`` take turns call by call, so
    that load from other processes on the shared machine hits all of them alike.
    """
    rows: dict[str, list] = {name: [] for name in pipelines}
    for i in range(runs + 2):
        for name, (predictor, impl, threads) in pipelines.items():
            torch.set_num_threads(threads)
            with ops.use_impl(impl):
                _, timings = predictor.predict_timed(cloud)
            if i >= 2:
                rows[name].append(timings.as_dict())
    results = {}
    for name, rs in rows.items():
        table = {k: np.array([r[k] for r in rs]) for k in rs[0]}
        result = {k: float(np.median(table[k])) for k in STAGES}
        result["total_p10_ms"] = float(np.percentile(table["total_ms"], 10))
        result["total_p90_ms"] = float(np.percentile(table["total_ms"], 90))
        result["num_candidates"] = int(table["num_candidates"][0])
        result["num_grasps"] = int(table["num_grasps"][0])
        result["runs"] = runs
        results[name] = result
    return results


def ground_around(cloud: np.ndarray, half_m: float) -> np.ndarray:
    """The cloud plus ground (z = 0) out to |x|, |y| < half_m at the spacing of its own ground."""
    from scipy.spatial import cKDTree

    ground = cloud[np.abs(cloud[:, 2]) < 0.002]
    spacing = float(np.median(cKDTree(ground).query(ground[::20], k=2)[0][:, 1]))
    g = np.arange(-half_m, half_m, spacing) + spacing / 2
    X, Y = np.meshgrid(g, g)
    lo, hi = cloud[:, :2].min(axis=0), cloud[:, :2].max(axis=0)
    outside = (lo[0] > X) | (hi[0] < X) | (lo[1] > Y) | (hi[1] < Y)
    ring = np.stack([X[outside], Y[outside], np.zeros(int(outside.sum()))], axis=1)
    return np.concatenate([cloud, ring])


def measure_wide(checkpoint: Path, full: np.ndarray, runs: int) -> dict:
    """Planner calls on the training window, the 0.4 m crop and a 1 m table, on one core."""
    if not checkpoint.is_file():
        log.warning("no checkpoint at %s: skipping the wide clouds", checkpoint)
        return {}
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    torch.set_num_threads(1)
    predictor = GraspPredictor.from_checkpoint(checkpoint)
    in_window = np.all(np.abs(full[:, :2]) < 0.1, axis=1)
    clouds = {
        "window_0.2m": full[in_window],
        "crop_0.4m": full,
        "table_1m": ground_around(full, 0.5),
    }
    out: dict = {"checkpoint": str(checkpoint), "cores": 1, "torch_threads": 1}
    for name, cloud in clouds.items():
        rows = []
        for i in range(runs + 2):
            grasps, timings = predictor.predict_timed(cloud)
            if i >= 2:
                rows.append(timings.as_dict())
        totals = np.array([r["total_ms"] for r in rows])
        out[name] = {
            "num_points": int(len(cloud)),
            "extent_m": float(np.max(cloud[:, :2].max(axis=0) - cloud[:, :2].min(axis=0))),
            "num_windows": int(rows[0]["num_windows"]),
            "num_grasps": len(grasps),
            "below_threshold": bool(grasps.below_threshold),
            **{k: float(np.median([r[k] for r in rows])) for k in STAGES},
            "total_p10_ms": float(np.percentile(totals, 10)),
            "total_p90_ms": float(np.percentile(totals, 90)),
            "runs": runs,
        }
        log.info("wide cloud %s: %s", name, out[name])
    base = out["window_0.2m"]["total_ms"]
    out["ratio_to_window"] = {k: out[k]["total_ms"] / base for k in clouds}
    out["target_crop_0.4m_ms"] = 500.0
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--model", type=Path, default=REPO / "conf" / "model" / "paper.yaml")
    parser.add_argument("--sizes", type=int, nargs="+", default=[8192, 50_000, 300_000])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--grasp-fraction", type=float, default=0.25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument(
        "--wide-checkpoint", type=Path, default=REPO / "models" / "graspnet2_cpu.ckpt"
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("graspnet2").setLevel(logging.WARNING)
    load_before = os.getloadavg()

    rng = np.random.default_rng(args.seed)
    scene = make_scene(rng)
    T_world_cam = camera_pose_on_sphere(np.zeros(3), 0.6, 65.0, 30.0)
    depth_config = DepthInputConfig()
    with make_renderer(scene) as renderer:
        big = CameraIntrinsics.from_fov(1024, 768, 42.5)
        cloud = cloud_from_depth(renderer.render(T_world_cam, big).depth, big, depth_config)
        vga = CameraIntrinsics()
        depth_vga = renderer.render(T_world_cam, vga).depth
    full = cloud.points_scene
    log.info("scene cloud: %d points in |x|, |y| < 0.2 m", len(full))
    cloud_from_depth(depth_vga, vga, depth_config)  # imports open3d
    depth_ms = timed_median(lambda: cloud_from_depth(depth_vga, vga, depth_config), args.runs)

    if args.checkpoint is not None:
        net = GraspPredictor.from_checkpoint(args.checkpoint).net
        weights = str(args.checkpoint)
    else:
        torch.manual_seed(args.seed)
        net = GraspNet(GraspNetConfig.from_yaml(args.model))
        weights = f"random (torch seed {args.seed}); latency does not depend on the weights"
    net.eval()

    # one network pass in every pipeline below but "default_*" and "four_*": the 100 ms target
    # and the history are of one pass; the default averages the half turn (symmetry_passes=2)
    selection = dict(collision_check=True, nms=True, symmetry_passes=1)
    results: dict[str, dict] = {}
    for size in args.sizes:
        if size > len(full):
            log.warning("the scene cloud has only %d points: skipping %d", len(full), size)
            continue
        points = full[np.sort(rng.choice(len(full), size=size, replace=False))]
        probe = GraspPredictor(net, PredictorConfig(symmetry_passes=1))  # as the pipelines
        prob = probe.run_network(probe.prepare(points).points_net)["category_prob"]
        threshold = float(np.quantile(prob, 1.0 - args.grasp_fraction))
        threshold = min(max(threshold, 0.0), 0.999999)
        fast = GraspPredictor(net, PredictorConfig(category_threshold=threshold, **selection))
        plain = GraspPredictor(
            net,
            PredictorConfig(category_threshold=threshold, geometry_method="dense", **selection),
        )
        first = args.threads[0]
        pipelines = {f"fast_threads{t}": (fast, "auto", t) for t in args.threads}
        # the default minus the opening-vector refinement (inference/rotation.py), its cost
        unrefined = GraspPredictor(
            net,
            PredictorConfig(category_threshold=threshold, refine_rotation=False, **selection),
        )
        pipelines[f"fast_no_rotation_refinement_threads{first}"] = (unrefined, "auto", first)
        for passes, label in ((PredictorConfig().symmetry_passes, "default"), (4, "four")):
            averaged = GraspPredictor(
                net,
                PredictorConfig(
                    category_threshold=threshold, **{**selection, "symmetry_passes": passes}
                ),
            )
            pipelines[f"{label}_{passes}_passes_threads{first}"] = (averaged, "auto", first)
        if size > 8192:  # eq. 4 etc. on as many points as the network sees
            coarse = GraspPredictor(
                net,
                PredictorConfig(
                    category_threshold=threshold, geometry_max_points=8192, **selection
                ),
            )
            pipelines[f"fast_geometry8192_threads{first}"] = (coarse, "auto", first)
        key = f"baseline_threads{first}"
        pipelines[key] = (plain, "torch", first)
        row: dict[str, dict] = measure(pipelines, points, args.runs)
        row["loadavg"] = list(os.getloadavg())
        for name, values in row.items():
            if isinstance(values, dict):
                log.info(
                    "%7d points, %s: %s", size, name, {k: round(v, 1) for k, v in values.items()}
                )
        fast_key = f"fast_threads{args.threads[0]}"
        row["speedup_vs_baseline"] = {
            k: row[key][k] / row[fast_key][k] for k in STAGES if row[fast_key][k] > 0
        }
        row["category_threshold"] = threshold
        results[str(size)] = row

    wide = measure_wide(args.wide_checkpoint, full, args.runs)

    result = {
        "machine": machine_info(load_before),
        "network": {
            "config": str(
                args.model.relative_to(REPO) if args.model.is_relative_to(REPO) else args.model
            ),
            "weights": weights,
            "parameters": count_parameters(net),
        },
        "scene": {"objects": len(scene), "cloud_points": int(len(full)), "image": [1024, 768]},
        "settings": {
            "runs": args.runs,
            "grasp_fraction": args.grasp_fraction,
            "threads": args.threads,
            "predictor": dataclasses.asdict(PredictorConfig(**selection)),
        },
        "depth_to_cloud_640x480_ms": depth_ms,
        "target_total_ms": 100.0,
        "paper_total_ms": 102.0,
        "results": results,
        "wide_clouds": wide,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\ndepth 640x480 -> scene cloud: {depth_ms:.1f} ms")
    header = f"points   {'pipeline':<38}  " + "  ".join(f"{s[:-3]:>10}" for s in STAGES)
    print(header)
    for size, row in results.items():
        for name, values in row.items():
            if isinstance(values, dict) and "runs" in values:
                cells = "  ".join(f"{values[s]:10.1f}" for s in STAGES)
                print(f"{size:>7}  {name:<38}  {cells}")
    for name, values in wide.items():
        if isinstance(values, dict) and "num_points" in values:
            print(
                f"wide cloud {name:<16} {values['num_points']:>8} points, "
                f"{values['num_windows']} window(s): total {values['total_ms']:.0f} ms "
                f"(p90 {values['total_p90_ms']:.0f}), {values['num_grasps']} grasps"
            )
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
