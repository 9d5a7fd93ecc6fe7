"""Time Ferrari-Canny variants per grasp on a realistic mix -> outputs/bench/ferrari_canny.json.

The mix is the paper's planner geometry (IV.A) on a 40 x 60 x 100 mm ellipsoid: surface points,
approach along -n, the jaws closing along 18 rotations of r about n (r and -r are the same
grasp), contacts and normals by exact line/ellipsoid intersection. Most rotations leave a
friction cone (prefilter hits); the normals are generally not coplanar with the contact line,
unlike a box's.

Run: .venv/bin/python bench/ferrari_canny.py [--points 300] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import time
from pathlib import Path

import numpy as np
import scipy

from graspnet2.quality import (
    ferrari_canny,
    ferrari_canny_no_torsion,
    ferrari_canny_per_facet_qp,
    two_contact_prefilter,
)
from graspnet2.quality.hull import hull_epsilon
from graspnet2.quality.wrenches import grasp_wrenches

log = logging.getLogger(__name__)
OUT = Path(__file__).resolve().parents[1] / "outputs" / "bench" / "ferrari_canny.json"
SEMI_AXES = np.array([0.020, 0.030, 0.050])  # metres
MU, EDGES, SOFT_R = 0.2, 8, 0.005


def _chords(origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both intersections of lines o + t u (o inside) with the ellipsoid, and outward normals."""
    o, u = origin / SEMI_AXES, direction / SEMI_AXES
    a, b, c = np.sum(u * u, 1), 2 * np.sum(o * u, 1), np.sum(o * o, 1) - 1
    root = np.sqrt(b * b - 4 * a * c)
    t = np.stack([(-b - root) / (2 * a), (-b + root) / (2 * a)], axis=1)
    points = origin[:, None] + t[..., None] * direction[:, None]
    normals = points / SEMI_AXES**2
    return points, normals / np.linalg.norm(normals, axis=-1, keepdims=True)


def planner_mix(
    num_points: int, rotations: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's planner geometry on the ellipsoid: (num_points * rotations, 2, 3) each.

    At a random surface point p with outward normal n the gripper approaches along -n; the
    fingertip midpoint sits 5-20 mm deep at p - d n and the jaws close along r, rotated
    about n in ``rotations`` even steps. Contacts are where that closing line meets the surface.
    """
    g = rng.normal(size=(num_points, 3))
    p = g / np.linalg.norm(g / SEMI_AXES, axis=1, keepdims=True)
    n = p / SEMI_AXES**2
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    depth = rng.uniform(0.005, 0.020, size=num_points)
    origin = p - depth[:, None] * n
    inside = np.sum((origin / SEMI_AXES) ** 2, axis=1) < 1.0
    origin, n = origin[inside], n[inside]
    e1 = np.cross(n, rng.normal(size=3))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    theta = np.pi * np.arange(rotations) / rotations  # r and -r are the same grasp
    r = np.cos(theta)[None, :, None] * e1[:, None] + np.sin(theta)[None, :, None] * e2[:, None]
    origin = np.repeat(origin, rotations, axis=0)
    return _chords(origin, r.reshape(-1, 3))


def median_ms_per_grasp(fn, num: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)) / num


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=300, help="surface points (x 18 rotations)")
    parser.add_argument("--qp-grasps", type=int, default=200, help="subset for the slow QP")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    rng = np.random.default_rng(args.seed)
    points, normals = planner_mix(args.points, 18, rng)
    center = np.zeros(3)
    torque_scale = 1.0 / float(SEMI_AXES.max())
    kw = dict(mu=MU, num_cone_edges=EDGES, torque_scale=torque_scale)
    n_in = -normals
    hits = two_contact_prefilter(points, n_in, MU, torsion=True)
    hits_hard = two_contact_prefilter(points, n_in, MU, torsion=False)
    passed = ~hits

    q = ferrari_canny(points, normals, center, **kw, soft_finger_radius=SOFT_R)
    q_nt = ferrari_canny_no_torsion(points, normals, center, **kw)
    sub = slice(0, min(args.qp_grasps, len(points)))
    q_qp = ferrari_canny_per_facet_qp(points[sub], normals[sub], center, **kw)
    closed = q[sub] > 0
    w_all = grasp_wrenches(points, n_in, center, MU, EDGES, torque_scale, SOFT_R)

    def qhull_default_options() -> None:
        for w in w_all:
            hull_epsilon(w, fast=False)

    r = args.repeats
    k, k_pass, k_qp = len(points), int(passed.sum()), min(args.qp_grasps, len(points))
    pass_pts, pass_nrm = points[passed], normals[passed]
    hit_pts, hit_nrm = points[hits], normals[hits]
    timing = {
        "ferrari_canny_mix": median_ms_per_grasp(
            lambda: ferrari_canny(points, normals, center, **kw), k, r
        ),
        "ferrari_canny_prefilter_passed_only": median_ms_per_grasp(
            lambda: ferrari_canny(pass_pts, pass_nrm, center, **kw), k_pass, r
        ),
        "ferrari_canny_prefilter_hits_only": median_ms_per_grasp(
            lambda: ferrari_canny(hit_pts, hit_nrm, center, **kw), k - k_pass, r
        ),
        "ferrari_canny_mix_prefilter_off": median_ms_per_grasp(
            lambda: ferrari_canny(points, normals, center, **kw, prefilter=False), k, r
        ),
        "qhull_default_options_all_grasps_no_wrench_build": median_ms_per_grasp(
            qhull_default_options, k, r
        ),
        "ferrari_canny_no_torsion_mix": median_ms_per_grasp(
            lambda: ferrari_canny_no_torsion(points, normals, center, **kw), k, r
        ),
        "ferrari_canny_no_torsion_prefilter_passed_only": median_ms_per_grasp(
            lambda: ferrari_canny_no_torsion(points[~hits_hard], normals[~hits_hard], center, **kw),
            int((~hits_hard).sum()),
            r,
        ),
        "ferrari_canny_subset_for_qp": median_ms_per_grasp(
            lambda: ferrari_canny(points[sub], normals[sub], center, **kw), k_qp, r
        ),
        "ferrari_canny_subset_for_qp_prefilter_off": median_ms_per_grasp(
            lambda: ferrari_canny(points[sub], normals[sub], center, **kw, prefilter=False),
            k_qp,
            r,
        ),
        "ferrari_canny_per_facet_qp_subset": median_ms_per_grasp(
            lambda: ferrari_canny_per_facet_qp(points[sub], normals[sub], center, **kw),
            k_qp,
            max(1, r // 2),
        ),
    }
    qp_ms = timing["ferrari_canny_per_facet_qp_subset"]
    timing["speed_ratio_per_facet_qp_over_ferrari_canny"] = (
        qp_ms / timing["ferrari_canny_subset_for_qp"]
    )
    timing["speed_ratio_per_facet_qp_over_ferrari_canny_prefilter_off"] = (
        qp_ms / timing["ferrari_canny_subset_for_qp_prefilter_off"]
    )
    rel = np.abs(q_qp[closed] - q[sub][closed]) / q[sub][closed]
    fc = q > 0
    result = {
        "setup": {
            "grasps": k,
            "qp_grasps": k_qp,
            "repeats": r,
            "object": "ellipsoid semi-axes (m) " + str(SEMI_AXES.tolist()),
            "mix": "paper planner geometry, 18 closing rotations per surface point",
            "mu": MU,
            "num_cone_edges": EDGES,
            "soft_finger_radius_m": SOFT_R,
            "torque_scale_per_m": torque_scale,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "machine": platform.machine(),
        },
        "ms_per_grasp_median": timing,
        "mix": {
            "prefilter_hit_fraction_soft": float(hits.mean()),
            "prefilter_hit_fraction_hard": float(hits_hard.mean()),
            "force_closure_fraction_soft": float(fc.mean()),
            "no_torsion_positive_fraction": float((q_nt > 0).mean()),
            "soft_closure_with_line_outside_circular_cone": int(np.sum(fc & hits_hard)),
            "soft_closure_with_line_outside_fraction_of_closures": float(
                np.sum(fc & hits_hard) / max(int(fc.sum()), 1)
            ),
            "q_fc_soft_median_of_closures": float(np.median(q[fc])) if fc.any() else 0.0,
            "q_fc_soft_median_of_outside_line_closures": float(np.median(q[fc & hits_hard]))
            if np.any(fc & hits_hard)
            else 0.0,
        },
        "agreement_ferrari_canny_vs_per_facet_qp": {
            "grasps": k_qp,
            "same_verdicts": bool(np.array_equal(q_qp > 0, closed)),
            "max_relative_difference": float(rel.max()) if rel.size else 0.0,
        },
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    log.info("%s", json.dumps(result, indent=2))
    log.info("wrote %s", OUT)


if __name__ == "__main__":
    main()
