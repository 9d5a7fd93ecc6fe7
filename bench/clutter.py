"""Benchmark of the simulated clutter-removal benchmark on one core.

Writes outputs/bench/clutter.json: simulated grasp attempts per minute per core (scene building,
rendering, planning, execution and settling all included), and the median time of a planner
call, an execution and a round, for the paper protocol (6-object piles) and VGN's packed
protocol (5 objects), with the sampling-free ``HighestPointPlanner`` (the simulator's own cost)
and the shipped network (``--planners highest_point network``) measured in the same run; the
two-stage ``cascade`` (conf/grasp_planner/cascade.yaml: the network's first 32 grasps re-ranked
by a grasp classifier) is a third (``--planners network cascade``: its extra cost per call).
Each planner is its conf/grasp_planner/ node as evaluate.py composes it; ``NAME:OVERRIDE,...``
composes it with evaluate.py overrides, to time a setting against the default in one run:

    python bench/clutter.py [--rounds 3] [--objects 20] [--planners highest_point network]
    python bench/clutter.py --planners cascade cascade:grasp_planner.predictor.symmetry_passes=4
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _machine import machine_info  # noqa: E402  (bench/_machine.py)

from graspnet2.eval.clutter import RoundRecord, load_object_pool, round_path, run_clutter  # noqa: E402
from graspnet2.objects import RandomUrdfsConfig  # noqa: E402
from graspnet2.pipelines.evaluate import clutter_protocol  # noqa: E402
from graspnet2.pipelines.grasp_planners import planner_factory  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


#: the planners that can be measured: the conf/grasp_planner/ options (composed as evaluate.py
#: composes them), but the label oracle, which plans from privileged state at seconds a call
PLANNER_CHOICES = tuple(
    sorted(
        p.stem for p in (REPO / "conf" / "grasp_planner").glob("*.yaml") if p.stem != "label_oracle"
    )
)


def planner_node(name: str, overrides: tuple[str, ...] = ()) -> dict:
    """conf/grasp_planner/NAME.yaml as ``python evaluate.py grasp_planner=NAME`` composes it
    with ``overrides`` of evaluate.py, on one torch thread.
    """
    from graspnet2.pipelines.grasp_planners import composed_planner_node

    node = composed_planner_node(name, overrides)
    if "torch_threads" in node:
        node["torch_threads"] = 1
    return node


def bench_protocol(name: str, rounds: int, pool, planner: str = "highest_point") -> dict:
    protocol = clutter_protocol(name).replace(rounds=rounds, seeds=(0,))
    kind, overrides = parse_planner(planner)
    factory = planner_factory(planner_node(kind, overrides))
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = run_clutter(factory, pool, protocol, out, workers=1, progress=False)
        wall = time.perf_counter() - t0
        records = [RoundRecord.load(round_path(out, 0, r)) for r in range(rounds)]
    calls = [a for r in records for a in r.attempts]
    executed = [a for a in calls if a.executed]
    attempts = sum(r.num_attempts for r in records)
    steps = sum(r.physics_steps for r in records)
    planner_s = sum(a.planner_seconds for a in calls)
    execute_s = sum(a.execute_seconds for a in executed)
    round_s = sum(r.wall_seconds for r in records)
    return {
        "protocol": name,
        "planner": planner,
        "rounds": rounds,
        "attempts": attempts,
        "attempts_per_min_per_core": 60.0 * attempts / wall,
        "median_planner_call_s": float(np.median([a.planner_seconds for a in calls])),
        "median_execute_s": float(np.median([a.execute_seconds for a in executed])),
        "median_round_s": float(np.median([r.wall_seconds for r in records])),
        "physics_steps_per_s": steps / round_s,
        "fraction": {
            "planner": planner_s / round_s,
            "execute_and_settle": execute_s / round_s,
            "build_scene_and_render": 1.0 - (planner_s + execute_s) / round_s,
        },
        "success_rate": summary.success_rate,
        "completion_rate": summary.completion_rate,
        "end_reasons": summary.end_reasons,
        "wall_s": wall,
    }


def parse_planner(text: str) -> tuple[str, tuple[str, ...]]:
    """``NAME`` or ``NAME:OVERRIDE,OVERRIDE`` -> (the conf/grasp_planner name, the overrides).

    The overrides are split at every comma, so an override's value cannot hold one (no lists).

    Raises:
        argparse.ArgumentTypeError: an unknown planner name.
    """
    name, _, rest = text.partition(":")
    if name not in PLANNER_CHOICES:
        raise argparse.ArgumentTypeError(f"unknown planner {name!r}; valid: {PLANNER_CHOICES}")
    return name, tuple(o for o in rest.split(",") if o)


def _planner_arg(text: str) -> str:
    parse_planner(text)
    return text


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument(
        "--planners",
        nargs="+",
        default=["highest_point", "network"],
        type=_planner_arg,
        help=f"NAME or NAME:OVERRIDE,... with NAME one of {PLANNER_CHOICES}",
    )
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "bench" / "clutter.json")
    args = parser.parse_args()
    load_before = os.getloadavg()
    pool = load_object_pool(RandomUrdfsConfig(limit=args.objects).object_set())
    rows = [
        bench_protocol(name, args.rounds, pool, planner)
        for planner in args.planners
        for name in ("paper", "vgn_packed")
    ]
    result = {
        "benchmark": "clutter_removal",
        "object_set": f"random_urdfs[:{args.objects}]",
        "camera": "640 x 480, embree",
        "cores": 1,
        "runs": {f"{row['planner']}/{row['protocol']}": row for row in rows},
        "machine": machine_info(load_before),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
