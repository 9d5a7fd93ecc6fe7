"""Benchmark of single-object grasp planning (paper IV.A) on one core.

Writes outputs/bench/single_object.json: seconds per object (median over random_urdfs objects
and YCB objects when ../shared/ycb exists), candidates and Ferrari-Canny evaluations per second,
the split between sweep / contacts / quality, and the Ferrari-Canny speed ratio against a
straightforward per-facet QP implementation measured in the same run; and the slowest objects
re-planned the way label generation worked before the staged quality search and the fall-back bound
and without the work bounds (``slowest_vs_before``: CPU-second ratios measured in the same run).

    python bench/single_object.py [--urdfs 10] [--ycb 5] [--slowest 3]
"""

from __future__ import annotations

import os

# one core: pin BLAS / OpenMP threads before numpy loads
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _defaults import datagen_defaults  # noqa: E402

from graspnet2.labelling import LabellingConfig, close_jaws, plan_object  # noqa: E402
from graspnet2.objects import MeshFolderConfig, load_valid_objects  # noqa: E402
from graspnet2.pipelines.object_sets import object_settings  # noqa: E402
from graspnet2.quality import ferrari_canny, ferrari_canny_per_facet_qp  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
YCB = REPO.parent / "shared" / "ycb"


def bench_objects(objects, gripper, config, seed=0, search="staged"):
    rows = []
    for obj in objects:
        t0, c0 = time.perf_counter(), time.process_time()
        db = plan_object(obj, gripper, config, np.random.default_rng(seed), search=search)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0  # one core's cost, whatever else the machine runs
        t = db.meta["timings_s"]
        rows.append(
            {
                "name": obj.name,
                "major_score": db.major_score.tolist(),
                "major_q_fc": db.major_q_fc.tolist(),
                "seconds": wall,
                "cpu_seconds": cpu,
                "sampling_s": t["sampling"],
                "sweep_s": t["sweep"],
                "contacts_s": t["contacts"],
                "quality_s": t["quality"],
                "candidates": t["num_candidates"],
                "quality_evaluations": t["num_quality_evaluations"],
                "counts": db.meta["counts"],
            }
        )
        print(f"  {obj.name:>24s}: {wall:6.2f} s ({cpu:.2f} s CPU)  {db.meta['counts']}")
    return rows, db


def summarise(rows):
    if not rows:
        return None
    secs = np.array([r["seconds"] for r in rows])
    total = {
        k: float(sum(r[k] for r in rows))
        for k in ("sampling_s", "sweep_s", "contacts_s", "quality_s")
    }
    all_s = float(secs.sum())
    score = np.concatenate([r.pop("major_score") for r in rows])
    q_fc = np.concatenate([r.pop("major_q_fc") for r in rows])

    def spread(v):
        v = np.asarray(v)
        if len(v) == 0:
            return None
        return {
            "n": int(len(v)),
            "p10_p50_p90": np.percentile(v, [10, 50, 90]).round(6).tolist(),
            "coefficient_of_variation": float(v.std() / max(v.mean(), 1e-300)),
        }

    labels = {
        "score": spread(score),
        "score_fraction_at_1": float(np.mean(score >= 1.0)) if len(score) else None,
        "q_fc_raw": spread(q_fc),
    }
    return {
        "labels": labels,
        "objects": len(rows),
        "median_s_per_object": float(np.median(secs)),
        "max_s_per_object": float(secs.max()),
        "median_cpu_s_per_object": float(np.median([r["cpu_seconds"] for r in rows])),
        "max_cpu_s_per_object": float(max(r["cpu_seconds"] for r in rows)),
        "candidates_per_s": float(sum(r["candidates"] for r in rows) / all_s),
        "ferrari_canny_evaluations_per_s": float(
            sum(r["quality_evaluations"] for r in rows) / total["quality_s"]
        ),
        "split_fraction": {k[:-2]: v / all_s for k, v in total.items()},
        "per_object": rows,
    }


def bench_slowest(objects, rows, gripper, config, count):
    """The ``count`` slowest objects again, the same run: labelling before the staged quality
    search and the work bounds (every fall-back step, full search, every point), and the exact
    staged search with the fall-back and major bounds lifted (what the bounds save). CPU
    seconds, so the ratios hold under load."""
    by_name = {o.name: o for o in objects}
    slowest = sorted(rows, key=lambda r: -r["cpu_seconds"])[:count]
    unbounded = replace(
        config,
        max_supplementary=None,
        max_supplementary_per_object=None,
        max_majors=None,
        max_candidates=None,
    )
    out = []
    for row in slowest:
        obj = [by_name[row["name"]]]
        full, _ = bench_objects(obj, gripper, unbounded, search="all")
        staged, _ = bench_objects(obj, gripper, unbounded, search="staged")
        new = row["cpu_seconds"]
        out.append(
            {
                "name": row["name"],
                "cpu_s_default": new,
                "cpu_s_unbounded_full_search": full[0]["cpu_seconds"],
                "cpu_s_unbounded_staged_search": staged[0]["cpu_seconds"],
                "speedup_vs_before": full[0]["cpu_seconds"] / new,
                "speedup_staged_search_alone": full[0]["cpu_seconds"] / staged[0]["cpu_seconds"],
                "speedup_of_the_bounds": staged[0]["cpu_seconds"] / new,
                "counts_default": row["counts"],
                "counts_unbounded": full[0]["counts"],
            }
        )
    return out


def bench_ferrari_canny(objects, gripper, config, count=60, repeats=5):
    """ms per grasp on real jaw contacts of one object: the vectorised qhull-facet
    ferrari_canny (one batched call, as label generation uses it) against one QP per hull facet."""
    rng = np.random.default_rng(0)
    for obj in objects:
        db = plan_object(obj, gripper, LabellingConfig(num_points=60, num_rotations=12), rng)
        if db.num_major >= 10:
            break
    grasps = db.major_grasps()
    c = close_jaws(obj.mesh, grasps, gripper, config.contacts)
    P, N = c.points[c.valid][:count], c.normals[c.valid][:count]
    center, scale = obj.center_of_mass, db.meta["torque_scale"]

    def timed(fn):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            values = fn(P, N, center, torque_scale=scale)
            times.append((time.perf_counter() - t0) / len(P))
        return 1000 * float(np.median(times)), values

    fast_ms, fast_q = timed(ferrari_canny)
    qp_ms, qp_q = timed(ferrari_canny_per_facet_qp)
    return {
        "object": obj.name,
        "grasps": int(len(P)),
        "force_closure_fraction": float(np.mean(fast_q > 0)),
        "ferrari_canny_ms_per_grasp": fast_ms,
        "per_facet_qp_ms_per_grasp": qp_ms,
        "speed_ratio_qp_over_fast": qp_ms / fast_ms,
        "max_abs_difference": float(np.max(np.abs(fast_q - qp_q))),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--urdfs", type=int, default=10)
    parser.add_argument("--ycb", type=int, default=5)
    parser.add_argument(
        "--slowest", type=int, default=3, help="re-plan the N slowest objects the old way"
    )
    parser.add_argument(
        "--out", type=Path, default=REPO / "outputs" / "bench" / "single_object.json"
    )
    parser.add_argument(
        "--override", action="append", default=[], help="datagen override, e.g. labelling=paper"
    )
    args = parser.parse_args()
    # the project's labelling and object set (rescaled to fit the gripper) by default
    defaults = datagen_defaults(*args.override)
    gripper = defaults.gripper
    config = defaults.labelling
    urdf_kwargs = {**defaults.objects, "limit": args.urdfs + 2}
    urdf_set = object_settings(urdf_kwargs).object_set()
    urdfs, rejected = load_valid_objects(urdf_set, urdf_set.names())
    urdfs = urdfs[: args.urdfs]
    print(f"random_urdfs ({len(urdfs)} objects, {len(rejected)} rejected):")
    urdf_rows, _ = bench_objects(urdfs, gripper, config)
    ycb_rows, ycb = [], []
    if (YCB / "meshes").is_dir() and args.ycb > 0:
        ycb_set = MeshFolderConfig(root=str(YCB)).object_set()
        names = ycb_set.names()
        picks = [names[i] for i in np.linspace(0, len(names) - 1, args.ycb).astype(int)]
        ycb, _ = load_valid_objects(ycb_set, picks)
        print(f"YCB ({len(ycb)} objects):")
        ycb_rows, _ = bench_objects(ycb, gripper, config)
    print(f"the {args.slowest} slowest again, without the work bounds, full and staged search:")
    slowest = bench_slowest(urdfs + ycb, urdf_rows + ycb_rows, gripper, config, args.slowest)
    print("Ferrari-Canny: qhull facets vs per-facet QP ...")
    fc = bench_ferrari_canny(ycb + urdfs, gripper, config)
    urdf_summary, ycb_summary = summarise(urdf_rows), summarise(ycb_rows)
    result = {
        "benchmark": "single_object_planning",
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(), "threads": 1},
        "overrides": list(args.override),
        "objects": urdf_kwargs,
        "config": config.to_dict(),
        "gripper": gripper.to_dict(),
        "target_s_per_object": 10.0,
        "loadavg_after": os.getloadavg(),
        "random_urdfs": urdf_summary,
        "ycb": ycb_summary,
        "ferrari_canny": fc,
        "slowest_vs_before": slowest,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    for label, s in (("random_urdfs", urdf_summary), ("ycb", ycb_summary)):
        if s:
            split = json.dumps({k: round(v, 3) for k, v in s["split_fraction"].items()})
            print(
                f"{label}: median {s['median_s_per_object']:.2f} s/object "
                f"(max {s['max_s_per_object']:.2f}; CPU median {s['median_cpu_s_per_object']:.2f},"
                f" max {s['max_cpu_s_per_object']:.2f}), {s['candidates_per_s']:.0f} candidates/s, "
                f"{s['ferrari_canny_evaluations_per_s']:.0f} FC evals/s, split {split}; "
                f"labels: {json.dumps(s['labels'])}"
            )
    for r in slowest:
        print(
            f"{r['name']}: {r['cpu_s_default']:.2f} s CPU; unbounded + full search "
            f"{r['cpu_s_unbounded_full_search']:.2f} s (x{r['speedup_vs_before']:.2f}), "
            f"unbounded + staged {r['cpu_s_unbounded_staged_search']:.2f} s "
            f"(the bounds: x{r['speedup_of_the_bounds']:.2f})"
        )
    print(
        f"Ferrari-Canny {fc['ferrari_canny_ms_per_grasp']:.2f} ms/grasp vs per-facet QP "
        f"{fc['per_facet_qp_ms_per_grasp']:.1f} ms/grasp: x{fc['speed_ratio_qp_over_fast']:.0f}"
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
