"""Simulated clutter removal (paper VI.B, Table I; VGN's pile and packed benchmarks).

A round: ``num_objects`` objects are drawn from the pool and dropped (pile) or placed (packed)
in the tote (``sim.clutter.ClutterWorld``); then, until the tote is empty or the protocol ends
the round: one depth view -> :class:`PlannerInput` -> :func:`call_planner` -> the best grasp
(``grasps[0]``) is executed -> the held object is removed.

Protocols (:data:`PROTOCOLS`):

* ``paper``: 6 objects, at most 10 attempts per round, 20 rounds. A planner that returns no
  grasp (or raises) spends one failed attempt.
* ``vgn_pile`` / ``vgn_packed``: 5 objects, the round ends after 2 consecutive failed attempts,
  or as soon as the planner returns nothing (VGN's ``if len(grasps) == 0: break``; that call is
  recorded but is not an attempt), 100 rounds for each of 5 seeds.

A planner that raises always costs a failed attempt (its round goes on under the rules above).
A planner with ``needs_scene_state = True`` (an oracle) also gets the simulator's true scene,
:func:`scene_state` (PRIVILEGED, ``eval.planner.SceneState``).

Metrics (:func:`summarize`): success rate = successful grasps / attempts; completion
(declutter) rate = objects removed by grasps / objects in the rounds (after the scene settled:
objects lost while building a scene are not part of the round, as in VGN; objects pushed out of
the workspace later count as not removed); both per seed, then mean and std over seeds; and the
planner's mean wall time per call.

:func:`run_clutter` writes one JSON per round, atomically, to ``out_dir/rounds``: a rerun with the
same ``out_dir`` skips the finished rounds (resume), and ``out_dir/summary.json``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pickle
import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from graspnet2.atomic import atomic_write_json
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.planner import (
    GraspPlanner,
    PlannerInput,
    SceneState,
    call_planner,
    needs_scene_state,
    planner_name,
)
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh, ObjectSet, load_valid_objects
from graspnet2.sim.clutter import SCENE_KINDS, ClutterWorld, ClutterWorldConfig
from graspnet2.workers import process_pool, worker_count

log = logging.getLogger(__name__)

ROUND_FORMAT = "graspnet2.clutter_round"
ROUND_VERSION = 1
#: Reasons of attempts that never reached the gripper.
NO_GRASPS = "no grasps"
PLANNER_ERROR = "planner error"
#: Why a round ended.
END_CLEARED = "cleared"
END_MAX_ATTEMPTS = "max attempts"
END_CONSECUTIVE_FAILURES = "consecutive failures"
END_NO_GRASPS = "no grasps found"

ObjectsSource = Sequence[ObjectMesh] | Callable[[], Sequence[ObjectMesh]]


# ------------------------------------------------------------------------------- protocols
@dataclass(frozen=True)
class ClutterProtocol:
    """The rules of a clutter-removal benchmark.

    Attributes:
        name: identifier (the round files record it; resume checks it).
        num_objects: objects drawn per round (without replacement when the pool is big enough).
        scene: "pile" or "packed".
        max_attempts: a round ends after this many attempts (None: no limit).
        max_consecutive_failures: a round ends after this many failed attempts in a row
            (None: no limit).
        rounds: rounds per seed.
        seeds: one run of ``rounds`` rounds per seed; round r of seed s uses
            ``np.random.default_rng([s, r])``.
        end_on_no_grasps: the planner returning no grasp ends the round (VGN) instead of
            spending a failed attempt (paper).
    """

    name: str
    num_objects: int
    scene: str = "pile"
    max_attempts: int | None = None
    max_consecutive_failures: int | None = None
    rounds: int = 1
    seeds: tuple[int, ...] = (0,)
    end_on_no_grasps: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise EvaluationError(f"a clutter protocol needs a name, got {self.name!r}")
        if self.scene not in SCENE_KINDS:
            raise EvaluationError(
                f"protocol {self.name}: scene must be one of {SCENE_KINDS}, got {self.scene!r}"
            )
        _check_int(self.name, "num_objects", self.num_objects, 1)
        _check_int(self.name, "rounds", self.rounds, 0)
        for key in ("max_attempts", "max_consecutive_failures"):
            if getattr(self, key) is not None:
                _check_int(self.name, key, getattr(self, key), 1)
        if self.max_attempts is None and self.max_consecutive_failures is None:
            raise EvaluationError(
                f"protocol {self.name}: set max_attempts or max_consecutive_failures, or a "
                "planner that always fails would never end its round"
            )
        seeds = tuple(int(s) for s in self.seeds)
        if not seeds or len(set(seeds)) != len(seeds):
            raise EvaluationError(f"protocol {self.name}: seeds must be distinct, got {seeds}")
        object.__setattr__(self, "seeds", seeds)
        object.__setattr__(self, "num_objects", int(self.num_objects))
        object.__setattr__(self, "rounds", int(self.rounds))

    def replace(self, **changes: Any) -> ClutterProtocol:
        """A copy with some fields changed (e.g. fewer rounds for a quick run)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["seeds"] = list(self.seeds)
        return d

    def rules(self) -> dict[str, Any]:
        """The fields that make rounds comparable (everything but ``rounds`` and ``seeds``)."""
        d = self.to_dict()
        d.pop("rounds")
        d.pop("seeds")
        return d


def _check_int(protocol: str, key: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not float(value).is_integer() or int(value) < minimum:
        raise EvaluationError(f"protocol {protocol}: {key} must be an integer >= {minimum}")


PROTOCOLS: dict[str, ClutterProtocol] = {
    "paper": ClutterProtocol("paper", 6, "pile", max_attempts=10, rounds=20, seeds=(0,)),
    "vgn_pile": ClutterProtocol(
        "vgn_pile",
        5,
        "pile",
        max_consecutive_failures=2,
        rounds=100,
        seeds=(0, 1, 2, 3, 4),
        end_on_no_grasps=True,
    ),
    "vgn_packed": ClutterProtocol(
        "vgn_packed",
        5,
        "packed",
        max_consecutive_failures=2,
        rounds=100,
        seeds=(0, 1, 2, 3, 4),
        end_on_no_grasps=True,
    ),
}


def get_protocol(protocol: ClutterProtocol | str) -> ClutterProtocol:
    """A protocol, or the preset of that name.

    Raises:
        EvaluationError: an unknown preset name.
    """
    if isinstance(protocol, ClutterProtocol):
        return protocol
    if protocol not in PROTOCOLS:
        raise EvaluationError(
            f"unknown clutter protocol {protocol!r}; presets: {', '.join(PROTOCOLS)}"
        )
    return PROTOCOLS[protocol]


# ------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class AttemptRecord:
    """One planner call and, when it gave a grasp, its execution.

    Attributes:
        planner_seconds: wall time of the planner call.
        num_grasps: grasps the planner returned.
        counted: whether this is an attempt of the success rate (False only for VGN's final
            "no grasps found" call).
        success: an object was removed.
        reason: the gripper's outcome reason, "no grasps" or "planner error: ...".
        held_object: index (in the round's object list) of the removed object, or None.
        score: the executed grasp's score (None when nothing was executed).
        T_world_grasp: (4, 4) the executed grasp as nested lists (None when nothing was).
        execute_seconds: wall time of the simulated execution and settling.
        approach_fraction: how much of the approach the gripper travelled before a contact
            stopped it (1.0: all of it; None when nothing was executed).
        finger_gap_m: distance between the fingers after the lift (None when nothing was
            executed).
    """

    planner_seconds: float
    num_grasps: int
    counted: bool
    success: bool
    reason: str
    held_object: int | None = None
    score: float | None = None
    T_world_grasp: list | None = None
    execute_seconds: float = 0.0
    approach_fraction: float | None = None
    finger_gap_m: float | None = None

    @property
    def executed(self) -> bool:
        return self.T_world_grasp is not None


@dataclass(frozen=True)
class RoundRecord:
    """One round of a protocol (what the round's JSON file holds).

    Attributes:
        protocol: the protocol's :meth:`ClutterProtocol.rules` and name.
        planner: the planner's name.
        seed: the protocol seed.
        round: the round index within the seed.
        object_names: names of the drawn objects (index = object index).
        objects: objects in the scene once it settled (the denominator of completion).
        removed: objects removed by successful grasps.
        lost_setup: (name, reason) of drawn objects that did not make it into the scene.
        fell_out: (name, reason) of objects that left the workspace after a grasp attempt.
        attempts: the planner calls in order.
        end_reason: "cleared", "max attempts", "consecutive failures" or "no grasps found".
        wall_seconds: wall time of the whole round.
        physics_steps: simulated physics steps.
    """

    protocol: dict[str, Any]
    planner: str
    seed: int
    round: int
    object_names: list[str]
    objects: int
    removed: int
    lost_setup: list[list[str]]
    fell_out: list[list[str]]
    attempts: list[AttemptRecord]
    end_reason: str
    wall_seconds: float
    physics_steps: int

    @property
    def num_attempts(self) -> int:
        return sum(a.counted for a in self.attempts)

    @property
    def successes(self) -> int:
        return sum(a.success for a in self.attempts if a.counted)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {"format": ROUND_FORMAT, "version": ROUND_VERSION, **d}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RoundRecord:
        if data.get("format") != ROUND_FORMAT:
            raise EvaluationError(f"not a clutter round record (format {data.get('format')!r})")
        fields_ = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in fields_}
        values["attempts"] = [AttemptRecord(**a) for a in data["attempts"]]
        return cls(**values)

    @classmethod
    def load(cls, path: str | Path) -> RoundRecord:
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise EvaluationError(f"cannot read clutter round {path}: {exc}") from exc


# ------------------------------------------------------------------------------- a round
def draw_objects(
    pool: Sequence[ObjectMesh], count: int, rng: np.random.Generator
) -> list[ObjectMesh]:
    """``count`` objects of ``pool``, without replacement when the pool is large enough."""
    if len(pool) == 0:
        raise EvaluationError("the object pool is empty")
    idx = rng.choice(len(pool), size=count, replace=len(pool) < count)
    return [pool[int(i)] for i in idx]


def run_round(
    planner: GraspPlanner,
    pool: Sequence[ObjectMesh],
    protocol: ClutterProtocol,
    seed: int,
    round_index: int,
    gripper: GripperSpec | None = None,
    world_config: ClutterWorldConfig | None = None,
) -> RoundRecord:
    """Play one round of ``protocol`` (module docstring) with ``planner``.

    Args:
        planner: any :class:`GraspPlanner` (scene-frame grasps, best first).
        pool: the objects to draw from.
        protocol: the rules.
        seed: the protocol seed; with ``round_index`` it fixes the objects, the scene, the
            cameras and the planner seeds.
        round_index: the round within the seed.
        gripper: the gripper (default: the paper's 60 mm gripper).
        world_config: scene building, camera and execution settings; its ``scene`` is
            replaced by the protocol's.

    Returns:
        The round's record. Planner failures are recorded, never raised.
    """
    t0 = time.perf_counter()
    gripper = gripper or GripperSpec()
    config = dataclasses.replace(world_config or ClutterWorldConfig(), scene=protocol.scene)
    rng = np.random.default_rng([int(seed), int(round_index)])
    objects = draw_objects(pool, protocol.num_objects, rng)
    name = planner_name(planner)
    privileged = needs_scene_state(planner)  # an oracle: it also gets the true scene
    attempts: list[AttemptRecord] = []
    with ClutterWorld(objects, gripper, config, rng) as world:
        consecutive = 0
        while True:
            counted = sum(a.counted for a in attempts)
            if world.num_remaining == 0:
                end = END_CLEARED
                break
            if protocol.max_attempts is not None and counted >= protocol.max_attempts:
                end = END_MAX_ATTEMPTS
                break
            limit = protocol.max_consecutive_failures
            if limit is not None and consecutive >= limit:
                end = END_CONSECUTIVE_FAILURES
                break
            obs = world.observe()
            request = PlannerInput(
                points_scene=obs.points_world,
                depth_m=obs.depth,
                intrinsics=obs.intrinsics,
                T_scene_cam=obs.T_world_cam,
                seed=int(rng.integers(2**31)),
                scene_state=scene_state(world, (seed, round_index)) if privileged else None,
            )
            result = call_planner(planner, request)
            grasps, error = result.grasps, result.error
            if error is None and grasps.frame != "scene":
                error = f"grasps are in frame {grasps.frame!r}, expected 'scene'"
            if error is None and len(grasps) == 0 and protocol.end_on_no_grasps:
                attempts.append(AttemptRecord(result.seconds, 0, False, False, NO_GRASPS))
                end = END_NO_GRASPS
                break
            if error is not None or len(grasps) == 0:
                reason = NO_GRASPS if error is None else f"{PLANNER_ERROR}: {error}"
                log.info(
                    "%s seed %d round %d: failed attempt (%s)", name, seed, round_index, reason
                )
                attempts.append(AttemptRecord(result.seconds, len(grasps), True, False, reason))
                consecutive += 1
                continue
            attempts.append(_execute(world, grasps, result.seconds))
            consecutive = 0 if attempts[-1].success else consecutive + 1
        record = RoundRecord(
            protocol={"name": protocol.name, **protocol.rules()},
            planner=name,
            seed=int(seed),
            round=int(round_index),
            object_names=[o.name for o in objects],
            objects=world.num_placed,
            removed=sum(a.success for a in attempts),
            lost_setup=[[o.name, o.reason] for o in world.lost_during("setup")],
            fell_out=[[o.name, o.reason] for o in world.lost_during("attempt")],
            attempts=attempts,
            end_reason=end,
            wall_seconds=time.perf_counter() - t0,
            physics_steps=world.physics_steps,
        )
    return record


def scene_state(world: ClutterWorld, episode: tuple[int, ...] | None = None) -> SceneState:
    """The PRIVILEGED true state of ``world`` (remaining objects, current poses) for oracles;
    ``episode`` names the round (``(seed, round)``)."""
    remaining = world.remaining
    return SceneState(
        objects=tuple(world.objects[k] for k in remaining),
        T_scene_obj=np.stack([world.T_world_obj(k) for k in remaining]).reshape(-1, 4, 4),
        indices=tuple(remaining),
        episode=None if episode is None else tuple(int(e) for e in episode),
    )


def _execute(world: ClutterWorld, grasps: GraspSet, planner_seconds: float) -> AttemptRecord:
    t0 = time.perf_counter()
    T = grasps.poses[0]
    outcome = world.execute_grasp(T)
    return AttemptRecord(
        planner_seconds=planner_seconds,
        num_grasps=len(grasps),
        counted=True,
        success=outcome.success,
        reason=outcome.reason,
        held_object=outcome.held_object,
        score=float(grasps.score[0]),
        T_world_grasp=T.tolist(),
        execute_seconds=time.perf_counter() - t0,
        approach_fraction=float(outcome.approach_fraction),
        finger_gap_m=float(outcome.finger_gap_m),
    )


# ------------------------------------------------------------------------------- summary
def _rate(num: float, den: float) -> float:
    return float(num) / float(den) if den else float("nan")


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if not math.isnan(x)], dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


@dataclass(frozen=True)
class ClutterSummary:
    """The metrics of a set of rounds (NaN where a denominator is 0).

    Attributes:
        protocol: protocol name.
        planner: planner name(s), comma-separated.
        rounds: rounds summarised.
        attempts: counted attempts.
        successes: successful grasps.
        objects: objects in the rounds (after settling).
        removed: objects removed by grasps.
        fell_out: objects pushed out of the workspace during the rounds.
        success_rate: successes / attempts, all rounds pooled.
        completion_rate: removed / objects, all rounds pooled (the paper's CR).
        completion_rate_round_mean: mean over rounds of removed / objects (VGN's "percent
            cleared").
        per_seed: seed -> {"rounds", "attempts", "successes", "objects", "removed",
            "success_rate", "completion_rate"}.
        success_rate_mean / success_rate_std: over seeds (sample std, 0 for one seed).
        completion_rate_mean / completion_rate_std: over seeds.
        planner_seconds_mean / planner_seconds_median: over all planner calls.
        end_reasons: how many rounds ended for each reason.
    """

    protocol: str
    planner: str
    rounds: int
    attempts: int
    successes: int
    objects: int
    removed: int
    fell_out: int
    success_rate: float
    completion_rate: float
    completion_rate_round_mean: float
    per_seed: dict[int, dict[str, float]] = field(default_factory=dict)
    success_rate_mean: float = float("nan")
    success_rate_std: float = float("nan")
    completion_rate_mean: float = float("nan")
    completion_rate_std: float = float("nan")
    planner_seconds_mean: float = float("nan")
    planner_seconds_median: float = float("nan")
    end_reasons: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes None)."""
        return _json_ready(dataclasses.asdict(self))

    def metrics(self) -> dict[str, float]:
        """The headline numbers, for a pipeline's ``run(cfg) -> dict[str, float]``."""
        return {
            "clutter/success_rate": self.success_rate,
            "clutter/completion_rate": self.completion_rate,
            "clutter/success_rate_std": self.success_rate_std,
            "clutter/completion_rate_std": self.completion_rate_std,
            "clutter/planner_seconds": self.planner_seconds_mean,
        }


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    return value


def summarize(records: Sequence[RoundRecord]) -> ClutterSummary:
    """Success and completion rates of ``records`` (module docstring), per seed and pooled."""
    by_seed: dict[int, list[RoundRecord]] = {}
    for r in records:
        by_seed.setdefault(r.seed, []).append(r)
    per_seed = {}
    for seed, rs in sorted(by_seed.items()):
        att = sum(r.num_attempts for r in rs)
        suc = sum(r.successes for r in rs)
        obj = sum(r.objects for r in rs)
        rem = sum(r.removed for r in rs)
        per_seed[seed] = {
            "rounds": len(rs),
            "attempts": att,
            "successes": suc,
            "objects": obj,
            "removed": rem,
            "success_rate": _rate(suc, att),
            "completion_rate": _rate(rem, obj),
        }
    sr_mean, sr_std = _mean_std([s["success_rate"] for s in per_seed.values()])
    cr_mean, cr_std = _mean_std([s["completion_rate"] for s in per_seed.values()])
    times = [a.planner_seconds for r in records for a in r.attempts]
    ends: dict[str, int] = {}
    for r in records:
        ends[r.end_reason] = ends.get(r.end_reason, 0) + 1
    attempts = sum(r.num_attempts for r in records)
    successes = sum(r.successes for r in records)
    objects = sum(r.objects for r in records)
    removed = sum(r.removed for r in records)
    round_cr = [_rate(r.removed, r.objects) for r in records]
    return ClutterSummary(
        protocol=",".join(sorted({r.protocol.get("name", "?") for r in records})),
        planner=",".join(sorted({r.planner for r in records})),
        rounds=len(records),
        attempts=attempts,
        successes=successes,
        objects=objects,
        removed=removed,
        fell_out=sum(len(r.fell_out) for r in records),
        success_rate=_rate(successes, attempts),
        completion_rate=_rate(removed, objects),
        completion_rate_round_mean=_mean_std(round_cr)[0],
        per_seed=per_seed,
        success_rate_mean=sr_mean,
        success_rate_std=sr_std,
        completion_rate_mean=cr_mean,
        completion_rate_std=cr_std,
        planner_seconds_mean=float(np.mean(times)) if times else float("nan"),
        planner_seconds_median=float(np.median(times)) if times else float("nan"),
        end_reasons=ends,
    )


# ------------------------------------------------------------------------------- the run
def load_object_pool(object_set: ObjectSet, names: Sequence[str] | None = None) -> list[ObjectMesh]:
    """The valid objects of ``object_set`` (a picklable ``objects`` factory with partial).

    Raises:
        EvaluationError: when no object is usable.
    """
    pool, rejects = load_valid_objects(object_set, names)
    if not pool:
        raise EvaluationError(f"no usable object in {object_set!r} ({len(rejects)} rejected)")
    return pool


def round_path(out_dir: str | Path, seed: int, round_index: int) -> Path:
    """Where round ``round_index`` of ``seed`` is written."""
    return Path(out_dir) / "rounds" / f"seed{int(seed):04d}_round{int(round_index):04d}.json"


@dataclass(frozen=True)
class _Setup:
    planner_factory: Callable[[], GraspPlanner]
    objects: ObjectsSource
    protocol: ClutterProtocol
    gripper: GripperSpec
    world: ClutterWorldConfig
    out_dir: Path


#: The planner and objects of this process (built once per worker process).
_WORKER: dict[str, Any] = {}


def _init_worker(setup: _Setup) -> None:
    _WORKER.clear()
    _WORKER["setup"] = setup
    _WORKER["planner"] = setup.planner_factory()
    objects = setup.objects() if callable(setup.objects) else setup.objects
    _WORKER["pool"] = list(objects)


def _play(job: tuple[int, int]) -> dict[str, Any]:
    setup: _Setup = _WORKER["setup"]
    seed, r = job
    record = run_round(
        _WORKER["planner"], _WORKER["pool"], setup.protocol, seed, r, setup.gripper, setup.world
    )
    data = record.to_dict()
    atomic_write_json(round_path(setup.out_dir, seed, r), data, indent=1)
    return data


def run_clutter(
    planner_factory: Callable[[], GraspPlanner],
    objects: ObjectsSource,
    protocol: ClutterProtocol | str,
    out_dir: str | Path,
    *,
    workers: int = 1,
    gripper: GripperSpec | None = None,
    world_config: ClutterWorldConfig | None = None,
    progress: bool = True,
) -> ClutterSummary:
    """Run every round of ``protocol`` (resuming), write the round files and the summary.

    Args:
        planner_factory: zero-argument callable returning the planner; called once per worker
            process (picklable when ``workers`` > 1, e.g. ``functools.partial``).
        objects: the object pool, or a zero-argument callable returning it (picklable for
            ``workers`` > 1, e.g. ``partial(load_object_pool, object_set)``), evaluated once
            per worker.
        protocol: a :class:`ClutterProtocol` or a :data:`PROTOCOLS` name.
        out_dir: where ``rounds/*.json`` and ``summary.json`` go; rounds already there are
            skipped.
        workers: processes (0: all cores; 1: in this process).
        gripper: the gripper (default: the paper's 60 mm one).
        world_config: scene, camera and execution settings (the scene kind is the protocol's).
        progress: show a tqdm bar.

    Returns:
        The summary of all rounds of the protocol (finished earlier or now).

    Raises:
        EvaluationError: ``out_dir`` holds rounds of a protocol with other rules, or a round
            file is unreadable.
    """
    protocol = get_protocol(protocol)
    out_dir = Path(out_dir)
    setup = _Setup(
        planner_factory,
        objects,
        protocol,
        gripper or GripperSpec(),
        world_config or ClutterWorldConfig(),
        out_dir,
    )
    rules = {"name": protocol.name, **protocol.rules()}
    done: dict[tuple[int, int], RoundRecord] = {}
    todo: list[tuple[int, int]] = []
    for seed in protocol.seeds:
        for r in range(protocol.rounds):
            path = round_path(out_dir, seed, r)
            if not path.is_file():
                todo.append((seed, r))
                continue
            record = RoundRecord.load(path)
            if record.protocol != rules:
                raise EvaluationError(
                    f"{path} is a round of protocol {record.protocol}, not {rules}: use "
                    "another out_dir"
                )
            done[(seed, r)] = record
    if done:
        log.info(
            "resuming %s: %d of %d rounds done", protocol.name, len(done), len(done) + len(todo)
        )
    if todo:
        n = worker_count(workers, len(todo))
        bar = tqdm(
            total=len(todo),
            desc=f"clutter {protocol.name}",
            unit="round",
            dynamic_ncols=True,
            disable=not progress,
        )
        with bar:
            if n <= 1:
                _init_worker(setup)
                try:
                    for job in todo:
                        data = _play(job)
                        done[job] = RoundRecord.from_dict(data)
                        bar.update()
                finally:
                    _WORKER.clear()
            else:
                _check_picklable(setup)
                # workers end with the run (SIGTERM, Ctrl-C, kill -9 of this process)
                with process_pool(n, initializer=_init_worker, initargs=(setup,)) as pool:
                    futures = {pool.submit(_play, job): job for job in todo}
                    for future in as_completed(futures):
                        done[futures[future]] = RoundRecord.from_dict(future.result())
                        bar.update()
    records = [done[k] for k in sorted(done)]
    summary = summarize(records)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out_dir / "summary.json", summary.to_dict(), indent=1)
    log.info(
        "%s with %s: success %.3f, completion %.3f over %d rounds",
        protocol.name,
        summary.planner,
        summary.success_rate,
        summary.completion_rate,
        summary.rounds,
    )
    return summary


def _check_picklable(setup: _Setup) -> None:
    try:
        pickle.dumps(setup)
    except Exception as exc:  # noqa: BLE001 (any pickling failure means the same thing)
        raise EvaluationError(
            "with workers > 1 the planner factory and the objects must be picklable (use "
            f"functools.partial of module-level callables): {exc}"
        ) from exc
