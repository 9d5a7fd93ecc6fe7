"""Benchmark of scene sample generation (paper Algorithm 1) on one core, with the project's
defaults (conf/datagen.yaml: the labelling, objects rescaled to fit the gripper, label
transfer with its analytic check).

Writes outputs/bench/scenes.json: labelled samples per minute per core for m = 1..8 objects
with 5 cameras, split into drop, collision checks, rendering, label transfer and labelling,
with the category positives per view; and the scene
collision checks against a plain implementation (one python-fcl call per gripper box and
obstacle, ground included, no numpy prefilter) on the same scenes in the same run.

    python bench/scenes.py [--scenes-per-m 3] [--objects 20] [--override scene=paper ...]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _defaults import datagen_defaults  # noqa: E402

from graspnet2.labelling import database_path, plan_object  # noqa: E402
from graspnet2.labelling.scene_grasps import SceneGraspConfig, label_scene_grasps  # noqa: E402
from graspnet2.objects import load_valid_objects  # noqa: E402
from graspnet2.pipelines.object_sets import object_settings  # noqa: E402
from graspnet2.scenes import SceneGenerator  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def ensure_databases(object_set, names, db_dir: Path, gripper, planner) -> None:
    missing = [n for n in names if not database_path(db_dir, n).is_file()]
    objs, _ = load_valid_objects(object_set, missing)
    for obj in objs:
        db = plan_object(obj, gripper, planner, np.random.default_rng(0))
        db.save(database_path(db_dir, obj.name))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes-per-m", type=int, default=3)
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument("--db-dir", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "bench" / "scenes.json")
    parser.add_argument("--override", action="append", default=[], help="datagen override")
    args = parser.parse_args()
    defaults = datagen_defaults(*args.override)
    gripper = defaults.gripper
    kwargs = {**defaults.objects, "limit": args.objects}
    object_set = object_settings(kwargs).object_set()
    # databases depend on the labelling, the gripper and the object sizes: one folder per
    # configuration, named by its hash (a changed default must not reuse old databases)
    planned_with = json.dumps(
        {
            "labelling": dataclasses.asdict(defaults.labelling),
            "gripper": gripper.to_dict(),
            "objects": kwargs,
        },
        sort_keys=True,
        default=str,
    )
    tag = hashlib.sha1(planned_with.encode()).hexdigest()[:10]
    db_dir = args.db_dir or REPO / "outputs" / "bench" / f"objects_{tag}"
    ensure_databases(object_set, object_set.names(), db_dir, gripper, defaults.labelling)
    base = defaults.generator
    gen = SceneGenerator(object_set, db_dir, gripper, base)
    plain = SceneGraspConfig(use_prefilter=False)
    rows = []
    scene_index = 0
    for m in range(1, 9):
        gen.config = dataclasses.replace(
            base, drop=dataclasses.replace(base.drop, min_objects=m, max_objects=m)
        )
        for _ in range(args.scenes_per_m):
            t0, c0 = time.perf_counter(), time.process_time()
            result = gen.generate(scene_index, seed=123)
            wall = time.perf_counter() - t0
            # CPU seconds of this process: what one core costs, whatever else the machine runs
            cpu = time.process_time() - c0
            scene_index += 1
            row = {
                "m": m,
                "samples": len(result.samples),
                "wall_s": wall,
                "cpu_s": cpu,
                **result.timings_s,
                "counts": result.counts,
                "positives_per_view": [v["positives"] for v in result.views],
            }
            if result.scene_objects:
                t1 = time.perf_counter()
                baseline = label_scene_grasps(result.scene_objects, gripper, plain)
                row["collision_plain_s"] = time.perf_counter() - t1
                row["plain_fcl_calls"] = baseline.timings.fcl_calls
                row["same_result"] = bool(baseline.num_pos == result.counts["grasps_free"])
            rows.append(row)
            print(
                f"m={m} {result.scene_id}: {len(result.samples)} samples in {wall:.2f} s "
                f"(drop {result.timings_s['drop']:.2f}, "
                f"collision {result.timings_s['collision']:.3f}"
                f" vs plain {row.get('collision_plain_s', float('nan')):.3f}, "
                f"fall-back rotation sets {result.timings_s.get('fallback_rotations', 0.0):.2f}, "
                f"render {result.timings_s['render']:.2f},"
                f" labelling {result.timings_s['labelling']:.2f}"
                f" of which transfer {result.timings_s.get('transfer', 0.0):.2f}),"
                f" positives per view {[v['positives'] for v in result.views]}"
            )
    per_m = {}
    for m in range(1, 9):
        r = [x for x in rows if x["m"] == m]
        samples, wall = sum(x["samples"] for x in r), sum(x["wall_s"] for x in r)
        per_m[m] = {
            "samples_per_min_per_core": 60.0 * samples / wall,
            "median_scene_s": float(np.median([x["wall_s"] for x in r])),
            **{
                f"median_{k}_s": float(np.median([x[k] for x in r]))
                for k in ("drop", "collision", "render", "labelling", "transfer")
            },
            "median_collision_plain_s": float(
                np.median([x.get("collision_plain_s", np.nan) for x in r])
            ),
        }
    samples, wall = sum(x["samples"] for x in rows), sum(x["wall_s"] for x in rows)
    cpu = sum(x["cpu_s"] for x in rows)
    coll = np.array([x["collision"] for x in rows if "collision_plain_s" in x])
    coll_plain = np.array([x["collision_plain_s"] for x in rows if "collision_plain_s" in x])
    result = {
        "benchmark": "scene_samples",
        "overrides": list(args.override),
        "labelling": defaults.labelling.to_dict(),
        "transfer": dataclasses.asdict(base.transfer),
        "positives_per_view_median": float(
            np.median([p for x in rows for p in x["positives_per_view"]] or [np.nan])
        ),
        "views_without_positive_fraction": float(
            np.mean([p == 0 for x in rows for p in x["positives_per_view"]] or [np.nan])
        ),
        "cameras_per_scene": base.cameras_per_scene,
        "render_backend": base.observe.render.backend,
        "target_samples_per_min_per_core": 30.0,
        "samples_per_min_per_core_all_m": 60.0 * samples / wall,
        "samples_per_min_per_cpu_core_all_m": 60.0 * samples / cpu,
        "loadavg_after": os.getloadavg(),
        "per_m": per_m,
        "phase_fraction": {
            k: float(sum(x[k] for x in rows) / wall)
            for k in ("drop", "collision", "render", "labelling", "transfer")
        },
        "collision_speedup_vs_plain_fcl_median": float(
            np.median(coll_plain / np.maximum(coll, 1e-9))
        ),
        "collision_results_identical": all(x.get("same_result", True) for x in rows),
        "hours_for_20k_samples_on_2_cores": 20000 / (2 * 60.0 * samples / wall) / 60.0,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v for k, v in result.items() if k not in ("rows", "per_m")}, indent=1))
    for m, v in per_m.items():
        print(m, {k: round(x, 3) for k, x in v.items()})


if __name__ == "__main__":
    main()
