"""Calibration suite of the simulated gripper: good grasps lift, bad ones fail, the squeeze is set.

Writes outputs/bench/sim_calibration.json (``sim/calibration.py`` has the grasps and objects):

* ``good``: well-centred antipodal grasps (top-down and from the side, pose noise <= 2 mm and
  3 deg) on boxes, upright cylinders and spheres of 20-55 mm across the jaws at 5, 50, 200 and
  500 g, with the paper's 60 mm gripper (widths 20, 35, 50 mm) and the Franka hand (80 mm;
  20, 35, 55 mm), at finger speeds of 0.01, 0.04 and 0.1 m/s in turn: ``trials``, ``lift_rate``;
* ``bad``: fingertips well above a sphere's equator, jaws closing beside the object, a load
  heavier than 2 mu F: ``trials``, ``fail_rate``;
* the held squeeze over the set force per finger speed (min / median / max), the deepest finger
  penetration, the failure reasons of each kind, the rates by shape, mass, direction, gripper,
  and the physical parameters with their sources (docs/simulation.md).

The targets (issue 26): good lift >= 98 % of >= 400 trials, 5 g included; bad fail >= 95 %;
squeeze within 10 % of the set force at every speed; no finger sinks more than 1 mm.

    python bench/sim_calibration.py [--repeats 4] [--out outputs/bench/sim_calibration.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import logging
import os
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
from _machine import machine_info  # bench/_machine.py

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.sim.calibration import (
    SHAPES,
    CalibrationConfig,
    CalibrationObject,
    CalibrationTrial,
    bad_grasp,
    good_grasp,
    run_trial,
    side_grasp_height,
)
from graspnet2.sim.errors import SimConfigError

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench" / "sim_calibration.json"
MASSES_KG = (0.005, 0.05, 0.2, 0.5)
SPEEDS_M_S = (0.01, 0.04, 0.1)
#: gripper config name -> widths across the jaws it is tested on (its opening less 2 x 5 mm
#: of noise and clearance at most)
GRIPPERS = {"paper": (0.02, 0.035, 0.05), "franka_panda": (0.02, 0.035, 0.055)}
log = logging.getLogger("bench.sim_calibration")


def gripper_spec(name: str) -> GripperSpec:
    return GripperSpec.from_yaml(CONFIG_DIR / "gripper" / f"{name}.yaml")


def directions(obj: CalibrationObject, spec: GripperSpec, config: CalibrationConfig) -> tuple:
    """Side grasps where the palm clears the ground and a sphere is held below 17 deg."""
    try:
        side_grasp_height(obj, spec, config)
    except SimConfigError:
        return ("top",)
    return ("top", "side")


def trials(repeats: int, seed: int) -> list[tuple[str, CalibrationObject, object, float]]:
    """(gripper, object, grasp, finger speed) of the suite, in a fixed order."""
    rng = np.random.default_rng(seed)
    out = []
    speed = itertools.cycle(SPEEDS_M_S)
    for name, widths in GRIPPERS.items():
        spec = gripper_spec(name)
        config = CalibrationConfig(force_n=spec.max_grip_force_n)
        for shape, width, mass in itertools.product(SHAPES, widths, MASSES_KG):
            obj = CalibrationObject(shape, width, mass)
            for _ in range(repeats):
                for direction in directions(obj, spec, config):
                    grasp = good_grasp(obj, direction, rng, config, spec)
                    out.append((name, obj, grasp, next(speed)))
                kinds = ["bad_beside"]
                kinds += ["bad_friction_cone"] if shape == "sphere" else []
                kinds += ["bad_heavy"] if mass >= 0.2 else []
                for kind in kinds:
                    out.append((name, obj, bad_grasp(obj, kind, rng, config), 0.04))
    return out


def summarise(rows: list[dict]) -> dict:
    good = [r for r in rows if r["kind"] == "good"]
    bad = [r for r in rows if r["kind"] != "good"]

    def rate(rs, key="success"):
        return float(np.mean([r[key] for r in rs])) if rs else float("nan")

    by = defaultdict(dict)
    for field in ("shape", "mass_kg", "direction", "gripper", "finger_speed_m_s"):
        groups = defaultdict(list)
        for r in good:
            groups[str(r[field])].append(r)
        by[field] = {k: {"trials": len(v), "lift_rate": rate(v)} for k, v in sorted(groups.items())}
    squeeze = {}
    for speed in SPEEDS_M_S:
        ratios = [
            r["squeeze_n"] / r["force_n"]
            for r in good
            if r["finger_speed_m_s"] == speed and r["success"]
        ]
        squeeze[str(speed)] = {
            "trials": len(ratios),
            "min": float(np.min(ratios)),
            "median": float(np.median(ratios)),
            "max": float(np.max(ratios)),
        }
    penetration = [r["penetration_m"] for r in rows if np.isfinite(r["penetration_m"])]
    kinds = defaultdict(list)
    for r in bad:
        kinds[r["kind"]].append(r)
    return {
        "good": {
            "trials": len(good),
            "lift_rate": rate(good),
            "lift_rate_5g": rate([r for r in good if r["mass_kg"] == 0.005]),
            "reasons": dict(Counter(r["reason"] for r in good)),
            "by": by,
        },
        "bad": {
            "trials": len(bad),
            "fail_rate": 1.0 - rate(bad),
            "by_kind": {
                k: {
                    "trials": len(v),
                    "fail_rate": 1.0 - rate(v),
                    "reasons": dict(Counter(r["reason"] for r in v)),
                }
                for k, v in sorted(kinds.items())
            },
        },
        "squeeze_over_set_force": squeeze,
        "max_penetration_m": float(np.max(penetration)),
        "penetration_p99_m": float(np.percentile(penetration, 99)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    load_before = os.getloadavg()
    suite = trials(args.repeats, args.seed)
    log.info("%d trials", len(suite))
    rows: list[dict] = []
    specs = {name: gripper_spec(name) for name in GRIPPERS}
    t0 = time.perf_counter()
    for i, (name, obj, grasp, speed) in enumerate(suite):
        base = CalibrationConfig(force_n=specs[name].max_grip_force_n)
        config = dataclasses.replace(
            base, gripper=dataclasses.replace(base.gripper, finger_speed_m_s=speed)
        )
        trial: CalibrationTrial = run_trial(obj, grasp, specs[name], config)
        rows.append({**trial.as_dict(), "gripper": name, "finger_speed_m_s": speed})
        if (i + 1) % 100 == 0:
            log.info("%d / %d trials, %.0f s", i + 1, len(suite), time.perf_counter() - t0)
    config = CalibrationConfig()
    result = {
        "machine": machine_info(load_before),
        "seconds": time.perf_counter() - t0,
        **summarise(rows),
        "targets": {
            "good_lift_rate": 0.98,
            "good_trials": 400,
            "bad_fail_rate": 0.95,
            "squeeze_tolerance": 0.10,
            "max_penetration_m": 0.001,
        },
        "physics": {
            "gripper": dataclasses.asdict(config.gripper),
            "drop": dataclasses.asdict(config.drop),
            "pad_friction_effective": config.friction,
            "grippers": {name: dataclasses.asdict(spec) for name, spec in specs.items()},
        },
        "trials": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
    g, b = result["good"], result["bad"]
    print(f"good: {g['lift_rate']:.3f} lift of {g['trials']} (5 g: {g['lift_rate_5g']:.3f})")
    print(f"bad:  {b['fail_rate']:.3f} fail of {b['trials']}")
    for speed, s in result["squeeze_over_set_force"].items():
        print(f"squeeze / set force at {speed} m/s: {s['min']:.3f}-{s['max']:.3f}")
    print(f"deepest finger penetration: {result['max_penetration_m'] * 1e3:.2f} mm")
    print(f"written {args.out} in {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
