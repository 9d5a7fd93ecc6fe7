"""Does a static load test separate the grasps that slip? (docs/model_card.md, "What its first 5
grasps do in the simulator"): for each grasp of an agreement study, the largest multiple of
the held object's weight its contacts can hold, against what the simulator did:

    python scripts/load_study.py outputs/agreement/shipped_test_p0 \\
        outputs/agreement/shipped_test_p1 --dataset outputs/urdf/dataset --mu 0.8 \\
        --torsion-arm-m 0.008 --json docs/figures/load_study.json

The jaws are closed on the grasp's object as the label check closes them (the dataset's
``ContactConfig``). Each pad presses with at most the gripper's ``max_grip_force_n``; each
contact point contributes friction-cone edges (``--mu``, ``--cone-edges``) and torsion about
its normal of ``mu x --torsion-arm-m`` per newton of normal force (a patch's torsional friction
is 2/3 mu N a for a disc of radius a), all with unit normal force, so that a contact's share of
its pad's force bounds its tangential and torsional friction together (a linear coupling).
The load factor is the largest s for which some contact forces balance s times the weight
(at the centre of mass, gravity in the object's rest pose; ``scipy.optimize.linprog``): s >= 1
holds the object still. The study then reads the check's verdict with ``s >= t`` added, for
the thresholds ``--thresholds``, against the simulator's: precision, recall and kappa.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linprog

from graspnet2.atomic import atomic_write_json
from graspnet2.siblings import load_sibling

GRAVITY_M_S2 = 9.81
#: the load factor's upper bound in the LP (a grasp that holds this many times its weight)
MAX_FACTOR = 100.0


def contact_primitives(
    points: np.ndarray,
    normals_out: np.ndarray,
    center: np.ndarray,
    mu: float,
    cone_edges: int,
    torsion_arm_m: float,
) -> np.ndarray:
    """(C, E + 2, 6) wrenches [force N, torque N m about ``center``] of unit normal force at
    each of C contacts: the friction cone's E edges and the normal force with +- torsion.
    """
    n = -np.asarray(normals_out, np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    arms = np.asarray(points, np.float64) - center
    wrenches = []
    for theta in np.linspace(0.0, 2.0 * np.pi, cone_edges, endpoint=False):
        f = n + mu * (np.cos(theta) * t1 + np.sin(theta) * t2)
        wrenches.append(np.concatenate([f, np.cross(arms, f)], axis=1))
    for sign in (1.0, -1.0):
        torque = np.cross(arms, n) + sign * mu * torsion_arm_m * n
        wrenches.append(np.concatenate([n, torque], axis=1))
    return np.stack(wrenches, axis=1)


def load_factor(
    points: np.ndarray,
    normals_out: np.ndarray,
    center: np.ndarray,
    mass_kg: float,
    gravity_dir: np.ndarray,
    pad_force_n: float,
    mu: float,
    cone_edges: int = 8,
    torsion_arm_m: float = 0.008,
) -> float:
    """The largest multiple of the weight the contacts hold (0 where none; see the module
    docstring). ``points`` and ``normals_out`` are (C, 3), the first C/2 on one pad.
    """
    C = len(points)
    W = contact_primitives(points, normals_out, center, mu, cone_edges, torsion_arm_m)
    P = W.shape[1]
    nv = C * P
    A_eq = np.zeros((6, nv + 1))
    A_eq[:, :nv] = W.reshape(-1, 6).T
    A_eq[:3, nv] = mass_kg * GRAVITY_M_S2 * np.asarray(gravity_dir, np.float64)
    A_ub = np.zeros((2, nv + 1))  # each pad's normal forces sum to at most its force
    A_ub[0, : (C // 2) * P] = 1.0
    A_ub[1, (C // 2) * P : nv] = 1.0
    cost = np.zeros(nv + 1)
    cost[nv] = -1.0
    res = linprog(
        cost,
        A_ub=A_ub,
        b_ub=[pad_force_n, pad_force_n],
        A_eq=A_eq,
        b_eq=np.zeros(6),
        bounds=[(0.0, None)] * nv + [(0.0, MAX_FACTOR)],
        method="highs",
    )
    return float(res.x[nv]) if res.success else 0.0


def agreement(rows: list[tuple[bool, bool]]) -> dict[str, Any]:
    """Precision, recall and Cohen's kappa of (predicted, lifted) pairs
    (``eval.agreement_summary.agreement_metrics``), with how many were predicted positive."""
    from graspnet2.eval.agreement_summary import agreement_metrics

    counts = {
        "check+sim+": sum(p and s for p, s in rows),
        "check+sim-": sum(p and not s for p, s in rows),
        "check-sim+": sum(s and not p for p, s in rows),
        "check-sim-": sum(not p and not s for p, s in rows),
    }
    return {"passed": counts["check+sim+"] + counts["check+sim-"], **agreement_metrics(counts)}


def _grasp_factor(
    record: dict, sample: Any, T_world_obj: np.ndarray, builder: Any, setup: Any, args: Any
) -> float | None:
    """The load factor of one agreement record's grasp (None: the check named no object), its
    object at the settled pose the check and the simulator used (``T_world_obj``, (M, 4, 4)).
    """
    from graspnet2.geometry.grasp import GraspBatch
    from graspnet2.labelling.contacts import close_jaws

    k = record["object_index"]
    if k is None or k < 0:
        return None
    obj = builder.load(sample.object_names[k])
    T_obj = np.asarray(T_world_obj[k], np.float64)
    T = np.linalg.inv(T_obj) @ np.asarray(record["T_world_grasp"], np.float64)
    n = -T[:3, 2]
    batch = GraspBatch.create(
        (T[:3, 3] + record["depth_m"] * n)[None], n[None], T[:3, 0][None], record["depth_m"]
    )
    contacts = close_jaws(obj.mesh, batch, setup.gripper, setup.config.contacts)
    if not contacts.valid[0]:
        return 0.0
    return load_factor(
        contacts.points[0],
        contacts.normals[0],
        obj.center_of_mass,
        record["object_mass_kg"],
        T_obj[:3, :3].T @ np.array([0.0, 0.0, -1.0]),
        setup.gripper.max_grip_force_n,
        args.mu,
        args.cone_edges,
        args.torsion_arm_m,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", type=Path, nargs="+", help="agreement study directories")
    parser.add_argument("--dataset", type=Path, required=True, help="the studies' dataset")
    parser.add_argument("--split", default="test")
    parser.add_argument("--check", default="labels", help="the check variant to extend")
    parser.add_argument("--planner", default=None, help="only this planner's grasps")
    parser.add_argument("--mu", type=float, default=0.8)
    parser.add_argument("--cone-edges", type=int, default=8)
    parser.add_argument("--torsion-arm-m", type=float, default=0.008)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.5, 1, 2, 4, 8])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    spread_views = load_sibling(__file__, "agreement_study").spread_views
    from graspnet2.eval.judges.scenes import labelling_from_dataset

    views = {}
    for study in args.studies:
        for line in (study / "records.jsonl").read_text().splitlines()[1:]:
            view = json.loads(line)
            records = [
                r for r in view["records"] if args.planner is None or r["planner"] == args.planner
            ]
            views[(view["scene_id"], view["view_index"])] = (records, view["T_world_obj"])
    setup = labelling_from_dataset(args.dataset)
    builder = setup.builder()
    grasps = []  # (lifted, check positive, load factor)
    for sample in spread_views(args.dataset, args.split, None):
        records, settled = views.pop((sample.scene_id, int(sample.view_index)), ([], None))
        for record in records:
            factor = _grasp_factor(record, sample, settled, builder, setup, args)
            positive = record["check"][args.check] == "positive"
            grasps.append((record["sim"]["success"], positive, factor))
        if not views:
            break
    if views:
        raise SystemExit(
            f"{len(views)} studied views are not in {args.dataset}'s {args.split} split"
        )
    result = {
        "settings": {
            "studies": [str(s) for s in args.studies],
            "dataset": str(args.dataset),
            **{
                k: getattr(args, k)
                for k in ("split", "check", "planner", "mu", "cone_edges", "torsion_arm_m")
            },
        },
        "grasps": len(grasps),
        "check": agreement([(p, s) for s, p, _ in grasps]),
        "with_load": {
            str(t): agreement([(p and f is not None and f >= t, s) for s, p, f in grasps])
            for t in args.thresholds
        },
    }
    if args.json is not None:
        atomic_write_json(args.json, result, indent=1)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
