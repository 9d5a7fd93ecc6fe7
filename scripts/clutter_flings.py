"""Which objects a clutter round loses fast: replay rounds with every object's speed watched.

    python scripts/clutter_flings.py --set novel --seed 0 --rounds 0-19 \\
        --json outputs/debug/flings_novel_s0.json [--contact-erp 0.05] [OVERRIDE ...]

Replays the rounds of ``evaluate.py``'s clutter protocol (the README's sets: ``known`` is
random_urdfs 0-63; OVERRIDEs are evaluate.py's, e.g. ``grasp_planner=pointnetgpd``; the
replay reproduces a recorded round attempt for attempt) and, at every physics step of every
grasp, reads each object's horizontal speed. Per grasp phase (approach, close, lift, hold) an
object is *fast* when it exceeds ``--speed-m-s`` (default 0.5 m/s: five times the gripper's
fastest motion). For every object lost during an attempt (its centre of mass left the
footprint) the result names the first phase it was fast in, or ``slow``; ``fast`` counts the
objects other than the held one that were fast in some phase, once per attempt. ``--contact-erp``
sets Bullet's contact error reduction (``setPhysicsEngineParameter(contactERP=...)``; PyBullet's
is 0.08: the share of a penetration the solver removes per step, with the velocity that gives)
from closing to the end of the hold, the phases where the fingers press objects together.

It watches the simulator by wrapping ``SimGripper`` methods for the run (a diagnostic, not an
API); docs/model_card.md ("Where completion is lost, in the simulator") has its findings.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.atomic import atomic_write_json

#: PyBullet's contact error reduction (btContactSolverInfo::m_erp2), which its physics server
#: sets to 0.08 when it makes a world (bare Bullet's default is 0.2). getPhysicsEngineParameters
#: does not report it, so it cannot be read back: a box started 10 mm into the ground rebounds
#: in one step exactly as fast with contactERP=0.08 as with the default, 4x slower than at 0.2.
PYBULLET_CONTACT_ERP = 0.08
#: the README's known set
KNOWN_OBJECTS = (
    "clutter.known_objects=[{_target_: graspnet2.objects.RandomUrdfsConfig, start: 0, limit: 64,"
    " size_fit: {max_opening_m: 0.06, min_fraction: 0.3, max_fraction: 0.9, seed: 0}}]"
)


class SpeedWatch:
    """Per-phase peak horizontal speeds of every body but the gripper, for the current grasp."""

    def __init__(self, threshold_m_s: float) -> None:
        self.threshold_m_s = threshold_m_s
        self.phase = "approach"
        self.peaks: dict[tuple[str, int], float] = {}

    def start(self) -> None:
        self.phase, self.peaks = "approach", {}

    def sample(self, client: Any, gripper_body: int) -> None:
        for k in range(client.getNumBodies()):
            body = client.getBodyUniqueId(k)
            if body == gripper_body:
                continue
            speed = float(np.linalg.norm(client.getBaseVelocity(body)[0][:2]))
            key = (self.phase, body)
            if speed > self.peaks.get(key, 0.0):
                self.peaks[key] = speed

    def fast_phases(self, body: int) -> list[str]:
        """The phases, in order, in which ``body`` exceeded the threshold."""
        return [p for (p, b), v in self.peaks.items() if b == body and v > self.threshold_m_s]


@contextmanager
def watched(watch: SpeedWatch, contact_erp: float | None) -> Iterator[None]:
    """Wrap the simulated gripper's steps and phases for ``watch`` while the block runs."""
    import graspnet2.sim.gripper as gripper_module

    cls = gripper_module.SimGripper
    names = ("_step", "_close", "_move_linear", "_close_lift_and_hold")
    saved = {name: getattr(cls, name) for name in names}

    def step(self):
        saved["_step"](self)
        watch.sample(self.client, self.body)

    def close(self):
        watch.phase = "close"
        return saved["_close"](self)

    def move_linear(self, T_start, T_goal, speed, stop_on_contact):
        watch.phase = "approach" if stop_on_contact else "lift"
        result = saved["_move_linear"](self, T_start, T_goal, speed, stop_on_contact)
        if not stop_on_contact:
            watch.phase = "hold"
        return result

    def close_lift_and_hold(self, candidates, measurement):
        if contact_erp is None:
            return saved["_close_lift_and_hold"](self, candidates, measurement)
        self.client.setPhysicsEngineParameter(contactERP=contact_erp)
        try:
            return saved["_close_lift_and_hold"](self, candidates, measurement)
        finally:
            self.client.setPhysicsEngineParameter(contactERP=PYBULLET_CONTACT_ERP)

    replaced = {
        "_step": step,
        "_close": close,
        "_move_linear": move_linear,
        "_close_lift_and_hold": close_lift_and_hold,
    }
    for name, method in replaced.items():
        setattr(cls, name, method)
    try:
        yield
    finally:
        for name, method in saved.items():
            setattr(cls, name, method)


def replay(
    set_name: str,
    seed: int,
    rounds: list[int],
    overrides: list[str],
    threshold_m_s: float = 0.5,
    contact_erp: float | None = None,
) -> dict[str, Any]:
    """Replay ``rounds`` of ``seed`` and count the fast and the lost objects (module docstring)."""
    from hydra import compose, initialize_config_dir

    import graspnet2.sim.clutter_world as clutter_world
    from graspnet2.eval.clutter.loop import run_round
    from graspnet2.pipelines import predictor_node  # noqa: F401 (registers the predictor group)
    from graspnet2.pipelines.evaluate import (
        _object_specs,
        clutter_protocol,
        load_clutter_objects,
        planner_factory,
    )
    from graspnet2.pipelines.paths import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        known = (
            [] if any(o.startswith("clutter.known_objects") for o in overrides) else [KNOWN_OBJECTS]
        )
        cfg = compose("evaluate", [*known, *overrides])
    specs = _object_specs(cfg.clutter.get(f"{set_name}_objects"), f"clutter.{set_name}_objects")
    fraction = cfg.clutter.graspable_fraction
    limit = None if fraction is None else fraction * cfg.gripper.max_opening_m
    pool = load_clutter_objects([s for _, s in specs], limit)
    planner = planner_factory(cfg.grasp_planner)()
    watch = SpeedWatch(threshold_m_s)
    counts: dict[str, Any] = {"attempts": 0, "successes": 0, "objects": 0, "lost": 0, "fast": 0}
    fast: Counter = Counter()
    lost_by_phase: Counter = Counter()
    execute = clutter_world.ClutterWorld.execute_grasp

    def execute_watched(world, T_world_grasp):
        watch.start()
        bodies = {k: world.body(k) for k in world.remaining}
        before = len(world.lost)
        outcome = execute(world, T_world_grasp)
        lost = {o.index for o in world.lost[before:]}
        for k, body in bodies.items():
            if k == outcome.held_object:
                continue
            phases = watch.fast_phases(body)
            counts["fast"] += bool(phases)  # objects fast in some phase of this attempt
            fast.update((phase, outcome.reason) for phase in phases)
            if k in lost:
                lost_by_phase[phases[0] if phases else "slow"] += 1
        return outcome

    clutter_world.ClutterWorld.execute_grasp = execute_watched
    try:
        with watched(watch, contact_erp):
            for r in rounds:
                record = run_round(planner, pool, clutter_protocol(cfg.clutter.protocol), seed, r)
                counts["attempts"] += sum(a.counted for a in record.attempts)
                counts["successes"] += sum(a.success for a in record.attempts)
                counts["objects"] += record.objects
                counts["lost"] += len(record.fell_out)
    finally:
        clutter_world.ClutterWorld.execute_grasp = execute
    return {
        "settings": {
            "set": set_name,
            "seed": seed,
            "rounds": rounds,
            "overrides": overrides,
            "speed_m_s": threshold_m_s,
            "contact_erp": contact_erp,
        },
        **counts,
        "lost_by_first_fast_phase": dict(lost_by_phase),
        "fast_objects_by_phase_and_outcome": {f"{p} / {o}": n for (p, o), n in fast.items()},
    }


def _rounds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("overrides", nargs="*", help="evaluate.py overrides")
    parser.add_argument("--set", dest="set_name", default="novel", choices=("novel", "known"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", default="0-19", help="FIRST-LAST (inclusive) or one round")
    parser.add_argument("--speed-m-s", type=float, default=0.5)
    parser.add_argument("--contact-erp", type=float, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    overrides = args.overrides or ["grasp_planner=network"]
    result = replay(
        args.set_name,
        args.seed,
        _rounds(args.rounds),
        overrides,
        args.speed_m_s,
        args.contact_erp,
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.json, result, indent=1)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
