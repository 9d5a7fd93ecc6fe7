"""Time Ferrari-Canny variants per grasp on a realistic mix -> outputs/bench/ferrari_canny.json.

The mix is the paper's label-generation geometry (IV.A) on a 40 x 60 x 100 mm ellipsoid:
surface points, approach along -n, the jaws closing along 18 rotations of r about n (r and -r
are the same grasp), contacts and normals by exact line/ellipsoid intersection. Most rotations
leave a friction cone (prefilter hits); the normals are generally not coplanar with the contact
line, unlike a box's.

A second, near-antipodal set (chords within a few degrees of a principal axis, mostly in force
closure) times the qhull path itself, the Dex-Net-style per-facet QP and qhull's default
options on the same grasps.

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
    """The paper's label-generation geometry on the ellipsoid: (num_points * rotations, 2, 3) each.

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


def near_antipodal(num: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Chords near a random principal axis through points near the centre: (num, 2, 3) each."""
    origin = rng.uniform(-0.2, 0.2, size=(num, 3)) * SEMI_AXES
    direction = np.eye(3)[rng.integers(0, 3, size=num)] + rng.normal(scale=0.04, size=(num, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return _chords(origin, direction)


def median_ms_per_grasp(fn, num: int, repeats: int) -> float:
    """Median over repeats of (wall time of fn()) / num, in milliseconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)) / num


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=300, help="surface points (x 18 rotations)")
    parser.add_argument("--antipodal", type=int, default=400, help="near-antipodal grasps")
    parser.add_argument("--qp-grasps", type=int, default=200, help="of those, for the slow QP")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rng = np.random.default_rng(args.seed)
    center = np.zeros(3)
    torque_scale = 1.0 / float(SEMI_AXES.max())
    kw = dict(mu=MU, num_cone_edges=EDGES, torque_scale=torque_scale)
    r = args.repeats

    # Realistic mix: most grasps are prefilter hits.
    pts, nrm = planner_mix(args.points, 18, rng)
    hits = two_contact_prefilter(pts, -nrm, MU, torsion=True)
    hits_hard = two_contact_prefilter(pts, -nrm, MU, torsion=False)
    q = ferrari_canny(pts, nrm, center, **kw, soft_finger_radius=SOFT_R)
    q_nt = ferrari_canny_no_torsion(pts, nrm, center, **kw)
    fc = q > 0
    k = len(pts)
    mix_ms = {
        "ferrari_canny": median_ms_per_grasp(lambda: ferrari_canny(pts, nrm, center, **kw), k, r),
        "ferrari_canny_prefilter_hits_only": median_ms_per_grasp(
            lambda: ferrari_canny(pts[hits], nrm[hits], center, **kw), int(hits.sum()), r
        ),
        "ferrari_canny_prefilter_passed_only": median_ms_per_grasp(
            lambda: ferrari_canny(pts[~hits], nrm[~hits], center, **kw), int((~hits).sum()), r
        ),
        "ferrari_canny_no_torsion": median_ms_per_grasp(
            lambda: ferrari_canny_no_torsion(pts, nrm, center, **kw), k, r
        ),
    }
    outside = fc & hits_hard
    mix = {
        "grasps": k,
        "prefilter_hit_fraction_soft": float(hits.mean()),
        "prefilter_hit_fraction_hard": float(hits_hard.mean()),
        "force_closure_fraction_soft": float(fc.mean()),
        "no_torsion_positive_fraction": float((q_nt > 0).mean()),
        "soft_closures_with_line_outside_circular_cone": int(outside.sum()),
        "soft_closures_total": int(fc.sum()),
        "q_fc_median_of_soft_closures": float(np.median(q[fc])) if fc.any() else 0.0,
        "q_fc_median_of_line_outside_closures": float(np.median(q[outside]))
        if outside.any()
        else 0.0,
    }

    # The hull path: near-antipodal grasps, all methods on the same grasps.
    pts, nrm = near_antipodal(args.antipodal, rng)
    k = len(pts)
    sub = slice(0, min(args.qp_grasps, k))
    k_qp = min(args.qp_grasps, k)
    q = ferrari_canny(pts, nrm, center, **kw)
    q_nt = ferrari_canny_no_torsion(pts, nrm, center, **kw)
    q_qp = ferrari_canny_per_facet_qp(pts[sub], nrm[sub], center, **kw)
    closed = q[sub] > 0
    wrenches = grasp_wrenches(pts, -nrm, center, MU, EDGES, torque_scale, SOFT_R)

    def qhull_default_options() -> None:
        for w in wrenches:
            hull_epsilon(w, fast=False)

    hull_ms = {
        "ferrari_canny": median_ms_per_grasp(lambda: ferrari_canny(pts, nrm, center, **kw), k, r),
        "ferrari_canny_prefilter_off": median_ms_per_grasp(
            lambda: ferrari_canny(pts, nrm, center, **kw, prefilter=False), k, r
        ),
        "qhull_default_options_hull_only": median_ms_per_grasp(qhull_default_options, k, r),
        "ferrari_canny_no_torsion": median_ms_per_grasp(
            lambda: ferrari_canny_no_torsion(pts, nrm, center, **kw), k, r
        ),
        "ferrari_canny_qp_subset": median_ms_per_grasp(
            lambda: ferrari_canny(pts[sub], nrm[sub], center, **kw), k_qp, r
        ),
        "ferrari_canny_per_facet_qp_qp_subset": median_ms_per_grasp(
            lambda: ferrari_canny_per_facet_qp(pts[sub], nrm[sub], center, **kw),
            k_qp,
            max(1, r // 2),
        ),
    }
    qp_ms = hull_ms["ferrari_canny_per_facet_qp_qp_subset"]
    hull_ms["ferrari_canny_prefilter_off_qp_subset"] = median_ms_per_grasp(
        lambda: ferrari_canny(pts[sub], nrm[sub], center, **kw, prefilter=False), k_qp, r
    )
    hull_ms["speed_ratio_per_facet_qp_over_ferrari_canny"] = (
        qp_ms / hull_ms["ferrari_canny_qp_subset"]
    )
    hull_ms["speed_ratio_per_facet_qp_over_ferrari_canny_prefilter_off"] = (
        qp_ms / hull_ms["ferrari_canny_prefilter_off_qp_subset"]
    )
    rel = np.abs(q_qp[closed] - q[sub][closed]) / q[sub][closed]
    fast = np.array([hull_epsilon(w) for w in wrenches])
    default = np.array([hull_epsilon(w, fast=False) for w in wrenches])
    both = default > 0
    hull_set = {
        "grasps": k,
        "prefilter_hit_fraction_soft": float(
            two_contact_prefilter(pts, -nrm, MU, torsion=True).mean()
        ),
        "force_closure_fraction_soft": float((q > 0).mean()),
        "no_torsion_positive_fraction": float((q_nt > 0).mean()),
        "qp_grasps": k_qp,
        "qp_same_verdicts": bool(np.array_equal(q_qp > 0, closed)),
        "qp_max_relative_difference": float(rel.max()) if rel.size else 0.0,
        "fast_vs_default_qhull_options_same_verdicts": bool(np.array_equal(fast > 0, both)),
        "fast_vs_default_qhull_options_max_relative_difference": float(
            np.max(np.abs(fast[both] - default[both]) / default[both])
        )
        if both.any()
        else 0.0,
    }

    result = {
        "setup": {
            "object": "ellipsoid, semi-axes in metres " + str(SEMI_AXES.tolist()),
            "mu": MU,
            "num_cone_edges": EDGES,
            "soft_finger_radius_m": SOFT_R,
            "torque_scale_per_m": torque_scale,
            "repeats": r,
            "timer": "time.perf_counter, median over repeats of batch time / grasps",
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "machine": platform.machine(),
        },
        "planner_mix": {"ms_per_grasp_median": mix_ms, **mix},
        "near_antipodal": {"ms_per_grasp_median": hull_ms, **hull_set},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    log.info("%s", json.dumps(result, indent=2))
    log.info("wrote %s", OUT)


if __name__ == "__main__":
    main()
