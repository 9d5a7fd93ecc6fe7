"""Benchmark and census of the object sets: load time, rejects, sizes and gripper fit.

Loads every pybullet_data random_urdfs object (and every YCB object when ../shared/ycb exists) on
one core and writes outputs/bench/object_sets.json: median load time (read + convex hulls + weld
union + repair + validation) and weld-union time, rejects with reasons, the fraction of objects
wider than 60 / 80 / 85 mm on every axis, extent statistics, and, on a subset, how many surface
samples lie on faces inside the solid for the raw pieces, a plain union and the welded union.

    python bench/object_sets.py [--limit N] [--internal-check 100]
"""

from __future__ import annotations

import os

# one core: pin BLAS / OpenMP threads before numpy loads
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from tqdm import tqdm  # noqa: E402

from graspnet2.objects import (  # noqa: E402
    InvalidMeshError,
    MeshFolderConfig,
    ObjectMesh,
    RandomUrdfsConfig,
    fraction_wider_than_opening,
    weld_convex_pieces,
)

REPO = Path(__file__).resolve().parents[1]
YCB = REPO.parent / "shared" / "ycb"
OPENINGS_M = (0.060, 0.080, 0.085)
PROBE_M = 1e-4  # step along the normal; larger than the micrometre gaps between pieces

log = logging.getLogger("bench.object_sets")


def load_all(object_set, names):
    """Load each object, timing it; returns (objects, rows, rejects)."""
    objects, rows, rejects = [], [], []
    for name in tqdm(names, desc=type(object_set).__name__, unit="obj"):
        t0 = time.perf_counter()
        try:
            obj = object_set.load(name)
        except (InvalidMeshError, OSError) as err:
            reason = err.reason if isinstance(err, InvalidMeshError) else str(err)
            rejects.append({"name": name, "reason": reason})
            continue
        load_s = time.perf_counter() - t0
        weld_s = growth = overlap = None
        if hasattr(object_set, "weld_pieces"):  # random_urdfs: time the weld union alone
            t0 = time.perf_counter()
            object_set.weld_pieces(obj.collision_pieces)
            weld_s = time.perf_counter() - t0
            # Against the plain union: the solid the pieces describe (a few of them overlap).
            plain = weld_convex_pieces(obj.collision_pieces, 0.0)
            growth = obj.volume_m3 / plain.volume - 1.0
            overlap = 1.0 - plain.volume / sum(p.volume for p in obj.collision_pieces)
        t0 = time.perf_counter()
        row = describe(obj)
        row.update(load_s=load_s, weld_union_s=weld_s, properties_s=time.perf_counter() - t0)
        row["weld_volume_growth"] = growth
        row["piece_overlap_fraction"] = overlap
        objects.append(obj)
        rows.append(row)
    return objects, rows, rejects


def describe(obj: ObjectMesh) -> dict:
    return {
        "name": obj.name,
        "faces": len(obj.mesh.faces),
        "bodies": obj.body_count,
        "collision_pieces": len(obj.collision_pieces),
        "extents_m": obj.extents_m.round(5).tolist(),
        "obb_extents_m": obj.obb_extents_m.round(5).tolist(),
        "min_width_m": round(obj.min_width_m, 5),
        "volume_m3": obj.volume_m3,
        "mass_kg_at_500": obj.mass_kg(500.0),
        "max_vertex_distance_from_com_m": obj.max_vertex_distance_from_com_m,
    }


def quantiles(values, qs=(0, 5, 25, 50, 75, 95, 100)):
    values = np.asarray(values, dtype=np.float64)
    return {f"p{q}": float(np.percentile(values, q)) for q in qs} if values.size else {}


def summarise(objects, rows, rejects):
    obb = np.array([r["obb_extents_m"] for r in rows])
    load = [r["load_s"] for r in rows]
    weld = [r["weld_union_s"] for r in rows if r["weld_union_s"] is not None]
    growth = [r["weld_volume_growth"] for r in rows if r["weld_volume_growth"] is not None]
    fit = {}
    for opening in OPENINGS_M:
        key = f"{opening * 1e3:.0f}mm"
        fit[key] = {
            "obb": fraction_wider_than_opening(objects, opening, measure="obb"),
            "min_width": fraction_wider_than_opening(objects, opening, measure="min_width"),
        }
    shortest = obb[:, 0] if len(obb) else np.zeros(0)
    bodies, body_counts = np.unique([r["bodies"] for r in rows], return_counts=True)
    return {
        "objects_tried": len(rows) + len(rejects),
        "valid": len(rows),
        "rejected": rejects,
        "load_s": {"median": float(np.median(load)), **quantiles(load, (90, 99, 100))},
        "load_total_s": float(np.sum(load)),
        "weld_union_s": (
            {"median": float(np.median(weld)), **quantiles(weld, (90, 99, 100))} if weld else None
        ),
        "properties_s_median": float(np.median([r["properties_s"] for r in rows])),
        "weld_volume_growth": quantiles(growth, (50, 95, 99, 100)) if growth else None,
        "objects_with_pieces_overlapping_over_1e-4_of_volume": [
            r["name"] for r in rows if (r["piece_overlap_fraction"] or 0.0) > 1e-4
        ],
        "thinner_than_2mm": [r["name"] for r in rows if r["obb_extents_m"][0] < 0.002],
        "fraction_wider_than_opening_on_every_axis": fit,
        "obb_shortest_side_m": quantiles(shortest),
        "obb_middle_side_m": quantiles(obb[:, 1]),
        "obb_longest_side_m": quantiles(obb[:, 2]),
        "aabb_longest_side_m": quantiles([max(r["extents_m"]) for r in rows]),
        "min_width_m": quantiles([r["min_width_m"] for r in rows]),
        "shortest_side_clusters": {
            "below_45mm": float(np.mean(shortest < 0.045)),
            "45_to_75mm": float(np.mean((shortest >= 0.045) & (shortest <= 0.075))),
            "above_75mm": float(np.mean(shortest > 0.075)),
        },
        "bodies_histogram": {int(b): int(c) for b, c in zip(bodies, body_counts, strict=True)},
        "multi_body_objects": [r["name"] for r in rows if r["bodies"] > 1],
        "collision_pieces": quantiles([r["collision_pieces"] for r in rows]),
        "faces": quantiles([r["faces"] for r in rows]),
        "volume_m3": quantiles([r["volume_m3"] for r in rows]),
        "mass_kg_at_500": quantiles([r["mass_kg_at_500"] for r in rows]),
    }


def inside_fraction(samples_from: trimesh.Trimesh, solid: trimesh.Trimesh, n: int, seed: int):
    """Fraction of surface samples with solid just outside them (a face inside the solid)."""
    points, faces = trimesh.sample.sample_surface(samples_from, n, seed=seed)
    return float(solid.contains(points + PROBE_M * samples_from.face_normals[faces]).mean())


def internal_face_check(objects, count, weld_gap_m, samples=2000):
    """Raw pieces vs plain manifold union vs welded union on ``count`` evenly spread objects."""
    if count <= 0 or not objects:
        return None
    picks = [objects[i] for i in np.linspace(0, len(objects) - 1, count).round().astype(int)]
    raw_f, plain_f, welded_f, plain_bodies = [], [], [], []
    for k, obj in enumerate(tqdm(picks, desc="internal faces", unit="obj")):
        raw = trimesh.util.concatenate(list(obj.collision_pieces))
        plain = weld_convex_pieces(obj.collision_pieces, 0.0)  # plain manifold union
        raw_f.append(inside_fraction(raw, obj.mesh, samples, k))
        plain_f.append(inside_fraction(plain, obj.mesh, samples, k))
        welded_f.append(inside_fraction(obj.mesh, obj.mesh, samples, k))
        plain_bodies.append(plain.body_count)
    return {
        "objects": len(picks),
        "samples_per_object": samples,
        "probe_m": PROBE_M,
        "weld_gap_m_max": weld_gap_m,
        "raw_pieces_inside_fraction": quantiles(raw_f, (5, 50, 95)) | {"mean": np.mean(raw_f)},
        "plain_union_inside_fraction": quantiles(plain_f, (5, 50, 95)) | {"mean": np.mean(plain_f)},
        "plain_union_single_body_fraction": float(np.mean(np.array(plain_bodies) == 1)),
        "welded_union_inside_fraction": quantiles(welded_f, (5, 50, 95))
        | {"mean": np.mean(welded_f), "max": np.max(welded_f)},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="random_urdfs objects (all: 1000)")
    parser.add_argument("--internal-check", type=int, default=100, help="objects for that check")
    parser.add_argument("--ycb", type=Path, default=YCB, help="YCB mesh folder (skipped if absent)")
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "bench" / "object_sets.json")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    result = {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "trimesh": trimesh.__version__,
        },
        "threads": "one (OMP/BLAS pinned to 1)",
    }
    urdfs = RandomUrdfsConfig(limit=args.limit).object_set()
    gap = urdfs.config.weld_gap_m
    t0 = time.perf_counter()
    objects, rows, rejects = load_all(urdfs, urdfs.names())
    summary = summarise(objects, rows, rejects)
    summary["wall_s"] = time.perf_counter() - t0
    summary["internal_faces"] = internal_face_check(
        objects, min(args.internal_check, len(objects)), gap
    )
    result["random_urdfs"] = summary | {"per_object": rows}

    if args.ycb.is_dir():
        ycb = MeshFolderConfig(root=str(args.ycb)).object_set()
        objects, rows, rejects = load_all(ycb, ycb.names())
        result["ycb"] = summarise(objects, rows, rejects) | {
            "root": str(args.ycb),
            "per_object": rows,
        }
    else:
        log.warning("no YCB folder at %s: skipped", args.ycb)

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float))
    for key in ("random_urdfs", "ycb"):
        if key in result:
            brief = {k: v for k, v in result[key].items() if k not in ("per_object",)}
            print(key, json.dumps(brief, indent=1, default=float))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
