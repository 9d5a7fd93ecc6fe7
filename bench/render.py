"""Benchmark of the simulation layer: scene drops, tote wall height, depth rendering, observations.

Writes outputs/bench/render.json with

* ``wall_height``: for each tote wall height, over the same N drops of 8 random_urdfs objects, the
  fraction of objects kept in the footprint, the fraction that bounced over the walls and the
  fraction lost after the walls were removed, and the median drop time;
* ``drop_time_by_m``: wall-clock seconds and physics steps per drop for m = 1..8 objects;
* ``render``: median ms per 640 x 480 depth + segment image for each backend (embree ray casting,
  pybullet TinyRenderer, pybullet EGL; EGL also with llvmpipe pinned to one thread), renderer
  build time, and each backend's agreement with the exact geometry (ground points' |z|, object
  points' distance to their mesh) and with the embree image;
* ``observe``: deprojection + world transform + tote crop time per view, and points kept.

    python bench/render.py [--objects 100] [--drops 40] [--heights 0.08 0.12 ...] [--workers 2]
"""

from __future__ import annotations

import os

# one core per process: pin BLAS / OpenMP threads before numpy loads
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import asdict, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from graspnet2.geometry.camera import (  # noqa: E402
    CameraIntrinsics,
    deproject,
    sample_camera_pose,
    transform_points,
)
from graspnet2.objects import RandomUrdfsConfig, load_valid_objects  # noqa: E402
from graspnet2.sim import (  # noqa: E402
    DropConfig,
    ObserveConfig,
    RenderConfig,
    drop_scene,
    make_renderer,
    observe,
)

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench" / "render.json"
log = logging.getLogger("bench.render")

_OBJECTS: list = []


def _load_objects(limit: int) -> None:
    global _OBJECTS
    logging.getLogger("graspnet2").setLevel(logging.ERROR)
    _OBJECTS, _ = load_valid_objects(RandomUrdfsConfig(limit=limit).object_set())


def _draw(seed: int, m: int) -> tuple[list[int], np.random.Generator]:
    rng = np.random.default_rng(seed)
    return [int(i) for i in rng.choice(len(_OBJECTS), size=m, replace=False)], rng


def _drop_task(task: tuple[float, int, int]) -> dict:
    """One drop of m objects (drawn from ``seed``) with the given wall height."""
    wall_height, seed, m = task
    indices, rng = _draw(seed, m)
    config = DropConfig(wall_height_m=wall_height)
    scene = drop_scene([_OBJECTS[i] for i in indices], config, rng)
    return {
        "wall_height_m": wall_height,
        "m": m,
        "kept": len(scene),
        "escaped_with_walls": scene.stats.escaped_with_walls,
        "lost_without_walls": scene.stats.lost_without_walls,
        "seconds": scene.stats.wall_seconds,
        "steps": scene.stats.steps,
        "settled": scene.stats.settled,
    }


def bench_wall_heights(pool, heights, drops: int) -> dict:
    tasks = [(h, 10_000 + k, 8) for h in heights for k in range(drops)]
    rows = list(pool.map(_drop_task, tasks))
    out = {}
    for h in heights:
        r = [row for row in rows if row["wall_height_m"] == h]
        n = 8 * len(r)
        out[f"{h:.2f}"] = {
            "drops": len(r),
            "objects": n,
            "kept_fraction": sum(x["kept"] for x in r) / n,
            "bounced_over_walls_fraction": sum(x["escaped_with_walls"] for x in r) / n,
            "lost_after_wall_removal_fraction": sum(x["lost_without_walls"] for x in r) / n,
            "drops_keeping_all_8": sum(x["kept"] == 8 for x in r) / len(r),
            "median_kept": float(np.median([x["kept"] for x in r])),
            "median_seconds": float(np.median([x["seconds"] for x in r])),
            "not_settled": sum(not x["settled"] for x in r),
        }
        log.info("wall %.2f m: %s", h, out[f"{h:.2f}"])
    return out


def bench_drop_time(pool, per_m: int) -> dict:
    wall = DropConfig().wall_height_m
    tasks = [(wall, 20_000 + 100 * m + k, m) for m in range(1, 9) for k in range(per_m)]
    rows = list(pool.map(_drop_task, tasks))
    out = {}
    for m in range(1, 9):
        r = [row for row in rows if row["m"] == m]
        out[str(m)] = {
            "drops": len(r),
            "median_seconds": float(np.median([x["seconds"] for x in r])),
            "p90_seconds": float(np.percentile([x["seconds"] for x in r], 90)),
            "median_steps": float(np.median([x["steps"] for x in r])),
            "kept_fraction": sum(x["kept"] for x in r) / (m * len(r)),
        }
    return out


def _render_scenes(n_scenes: int, n_cams: int):
    """Default-config drops of 8 objects with cameras from sample_camera_pose."""
    scenes = []
    for s in range(n_scenes):
        indices, rng = _draw(30_000 + s, 8)
        objects = [_OBJECTS[i] for i in indices]
        dropped = drop_scene(objects, DropConfig(), rng)
        cams = [sample_camera_pose(rng) for _ in range(n_cams)]
        scenes.append((dropped.placed_meshes(objects), cams))
    return scenes


def _surface_error(scene, image, T_world_cam, K, rng) -> dict:
    """|z| of ground points and distance of object points to their own mesh (mm, p50/p99/max)."""
    points, pixel = deproject(image.depth, K)
    points = transform_points(T_world_cam, points)
    segment = image.segment.reshape(-1)[pixel]
    ground = np.abs(points[segment == -1, 2])
    dist = []
    for k, (mesh, T) in enumerate(scene):
        pts = points[segment == k]
        if len(pts) == 0:
            continue
        pts = pts[rng.choice(len(pts), size=min(200, len(pts)), replace=False)]
        local = transform_points(np.linalg.inv(T), pts)
        _, d, _ = trimesh.proximity.closest_point(mesh, local)
        dist.append(d)
    dist = np.concatenate(dist) if dist else np.zeros(1)

    def stats(x):
        return {
            "p50": 1e3 * float(np.median(x)),
            "p99": 1e3 * float(np.percentile(x, 99)),
            "max": 1e3 * float(np.max(x)),
        }

    return {"ground_abs_z_mm": stats(ground), "object_surface_distance_mm": stats(dist)}


def bench_render(backends, n_scenes: int, n_cams: int) -> dict:
    scenes = _render_scenes(n_scenes, n_cams)
    K = CameraIntrinsics()
    rng = np.random.default_rng(0)
    out: dict = {}
    reference = {}
    for backend in backends:
        times, builds, errors, agree = [], [], [], []
        for s, (scene, cams) in enumerate(scenes):
            t0 = time.perf_counter()
            renderer = make_renderer(scene, RenderConfig(backend=backend))
            builds.append(time.perf_counter() - t0)
            with renderer:
                renderer.render(cams[0], K)  # warm-up (caches, GL context)
                for c, T in enumerate(cams):
                    t0 = time.perf_counter()
                    image = renderer.render(T, K)
                    times.append(time.perf_counter() - t0)
                    if c == 0:
                        errors.append(_surface_error(scene, image, T, K, rng))
                    if backend == "embree":
                        reference[(s, c)] = image
                    elif (s, c) in reference:
                        ref = reference[(s, c)]
                        both = (ref.depth > 0) & (image.depth > 0)
                        diff = np.abs(ref.depth[both].astype(np.float64) - image.depth[both])
                        agree.append(
                            (
                                float((ref.segment == image.segment).mean()),
                                float(np.median(diff)),
                                float(np.percentile(diff, 99)),
                            )
                        )
        row = {
            "median_ms": 1e3 * float(np.median(times)),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
            "images": len(times),
            "build_ms_median": 1e3 * float(np.median(builds)),
            "surface_error": _merge_errors(errors),
        }
        if agree:
            a = np.array(agree)
            row["vs_embree"] = {
                "segment_agreement": float(a[:, 0].mean()),
                "depth_abs_diff_p50_mm": 1e3 * float(np.median(a[:, 1])),
                "depth_abs_diff_p99_mm": 1e3 * float(np.median(a[:, 2])),
            }
        out[backend] = row
        log.info("render %s: %s", backend, row)
    return out


def _merge_errors(errors: list[dict]) -> dict:
    merged = {}
    for key in errors[0]:
        merged[key] = {
            "p50": float(np.median([e[key]["p50"] for e in errors])),
            "p99": float(np.median([e[key]["p99"] for e in errors])),
            "max": float(np.max([e[key]["max"] for e in errors])),
        }
    return merged


def bench_observe(n_scenes: int, n_cams: int) -> dict:
    scenes = _render_scenes(n_scenes, n_cams)
    K = CameraIntrinsics()
    config = ObserveConfig()
    extra, points, noisy_extra = [], [], []
    noisy = replace(config, noise=replace(config.noise, enabled=True, dropout_fraction=0.01))
    rng = np.random.default_rng(0)
    for scene, cams in scenes:
        with make_renderer(scene, config.render) as renderer:
            for T in cams:
                t0 = time.perf_counter()
                renderer.render(T, K)
                t1 = time.perf_counter()
                obs = observe(renderer, T, K, config)
                t2 = time.perf_counter()
                observe(renderer, T, K, noisy, rng)
                t3 = time.perf_counter()
                extra.append((t2 - t1) - (t1 - t0))
                noisy_extra.append((t3 - t2) - (t1 - t0))
                points.append(len(obs))
    return {
        "deproject_transform_crop_ms_median": 1e3 * float(np.median(extra)),
        "with_noise_model_ms_median": 1e3 * float(np.median(noisy_extra)),
        "points_in_tote_median": float(np.median(points)),
        "points_in_tote_min": int(np.min(points)),
        "points_in_tote_max": int(np.max(points)),
        "views": len(points),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--objects", type=int, default=100, help="random_urdfs objects to draw from"
    )
    parser.add_argument("--drops", type=int, default=40, help="8-object drops per wall height")
    parser.add_argument(
        "--heights", type=float, nargs="+", default=[0.08, 0.12, 0.16, 0.20, 0.25, 0.30, 0.40]
    )
    parser.add_argument("--per-m", type=int, default=10, help="drops per object count m = 1..8")
    parser.add_argument("--render-scenes", type=int, default=4)
    parser.add_argument("--cameras", type=int, default=5)
    parser.add_argument("--backends", nargs="+", default=["embree", "tiny", "egl"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--render-only",
        action="store_true",
        help="only the render section, printed as JSON (used for EGL 1-thread)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _load_objects(args.objects)

    if args.render_only:
        print("RESULT " + json.dumps(bench_render(args.backends, args.render_scenes, args.cameras)))
        return

    result: dict = {
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
        },
        "objects": f"random_urdfs, first {args.objects} (valid: {len(_OBJECTS)})",
        "drop_config": asdict(DropConfig()),
        "render_config": asdict(RenderConfig()),
        "image": "640 x 480",
    }
    with ProcessPoolExecutor(
        args.workers, initializer=_load_objects, initargs=(args.objects,)
    ) as pool:
        t0 = time.perf_counter()
        result["wall_height"] = bench_wall_heights(pool, args.heights, args.drops)
        result["drop_time_by_m"] = bench_drop_time(pool, args.per_m)
        result["drop_note"] = (
            f"{args.workers} drops ran in parallel (one per core); sweep took "
            f"{time.perf_counter() - t0:.0f} s"
        )
    result["render"] = bench_render(args.backends, args.render_scenes, args.cameras)
    if "egl" in args.backends:
        env = dict(os.environ, LP_NUM_THREADS="1")
        cmd = [
            sys.executable,
            __file__,
            "--render-only",
            "--backends",
            "egl",
            "--objects",
            str(args.objects),
            "--render-scenes",
            str(args.render_scenes),
            "--cameras",
            str(args.cameras),
        ]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
        if lines:
            result["render"]["egl_llvmpipe_1_thread"] = json.loads(lines[-1][7:])["egl"]
    result["render_note"] = (
        "embree runs on one thread; egl is Mesa llvmpipe software GL, which uses every core "
        "unless LP_NUM_THREADS is set (egl_llvmpipe_1_thread)"
    )
    result["observe"] = bench_observe(2, args.cameras)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    log.info("wrote %s", OUT)


if __name__ == "__main__":
    main()
