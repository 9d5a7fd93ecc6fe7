"""Simulated clutter removal (paper VI.B, Table I; VGN's pile and packed benchmarks).

A round: ``num_objects`` objects are drawn from the pool and dropped (pile) or placed (packed)
in the tote (``sim.clutter_world.ClutterWorld``); then, until the tote is empty or the protocol ends
the round: one depth view -> :class:`PlannerInput` -> :func:`call_planner` -> the best grasp
(``grasps[0]``) is executed -> the held object is removed.

Protocols (conf/clutter/protocol/*.yaml, each a :class:`.protocol.ClutterProtocol`):

* ``paper``: 6 objects, at most 10 attempts per round, 20 rounds. A planner that returns no
  grasp (or raises) spends one failed attempt.
* ``vgn_pile`` / ``vgn_packed``: 5 objects, the round ends after 2 consecutive failed attempts,
  or as soon as the planner returns nothing (VGN's ``if len(grasps) == 0: break``; that call is
  recorded but is not an attempt), 100 rounds for each of 5 seeds.

A planner that raises always costs a failed attempt (its round goes on under the rules above).
A planner with ``needs_scene_state = True`` (an oracle) also gets the simulator's true scene,
:func:`scene_state` (PRIVILEGED, ``eval.grasp_planner.SceneState``).

Metrics (:func:`summarize`): success rate = successful grasps / attempts; completion
(declutter) rate = objects removed by grasps / objects in the rounds (after the scene settled:
objects lost while building a scene are not part of the round, as in VGN; objects pushed out of
the workspace later count as not removed); both per seed, then mean and std over seeds; and the
planner's mean wall time per call.

:func:`run_clutter` writes one JSON per round, atomically, to ``out_dir/rounds``: a rerun with the
same ``out_dir`` skips the finished rounds (resume), and ``out_dir/summary.json``. Rounds run
round-major (round r of every seed, then round r + 1), so a run stopped early covers all seeds.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pickle
import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from graspnet2.atomic import atomic_write_json
from graspnet2.eval.clutter.protocol import (
    END_CLEARED,
    END_CONSECUTIVE_FAILURES,
    END_MAX_ATTEMPTS,
    END_NO_GRASPS,
    NO_GRASPS,
    PLANNER_ERROR,
    AttemptRecord,
    ClutterProtocol,
    RoundRecord,
)
from graspnet2.eval.clutter.summary import ClutterSummary, summarize
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import (
    GraspPlanner,
    PlannerInput,
    PlannerResult,
    SceneState,
    call_planner,
    needs_scene_state,
    planner_name,
)
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh, ObjectSet, load_valid_objects
from graspnet2.sim.clutter_world import ClutterWorld, ClutterWorldConfig
from graspnet2.workers import process_pool, worker_count

log = logging.getLogger(__name__)


ObjectsSource = Sequence[ObjectMesh] | Callable[[], Sequence[ObjectMesh]]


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
    episode = _Episode(planner, name, privileged, protocol, seed, round_index)
    with ClutterWorld(objects, gripper, config, rng) as world:
        attempts, end = _play_attempts(world, rng, episode)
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


@dataclass(frozen=True)
class _Episode:
    """What stays fixed in a round: the planner (its name, whether it is an oracle), the
    rules and which round of which seed it is.
    """

    planner: GraspPlanner
    name: str
    privileged: bool
    protocol: ClutterProtocol
    seed: int
    round_index: int


def _play_attempts(
    world: ClutterWorld, rng: np.random.Generator, episode: _Episode
) -> tuple[list[AttemptRecord], str]:
    """Observe, plan and execute until the protocol ends the round: attempts, end reason."""
    protocol = episode.protocol
    attempts: list[AttemptRecord] = []
    consecutive = 0
    while True:
        end = _round_end(world, protocol, attempts, consecutive)
        if end is not None:
            return attempts, end
        result = _plan(world, rng, episode)
        grasps, error = result.grasps, _planner_error(result)
        if error is None and len(grasps) == 0 and protocol.end_on_no_grasps:
            attempts.append(AttemptRecord(result.seconds, 0, False, False, NO_GRASPS))
            return attempts, END_NO_GRASPS
        if error is not None or len(grasps) == 0:
            reason = NO_GRASPS if error is None else f"{PLANNER_ERROR}: {error}"
            log.info(
                "%s seed %d round %d: failed attempt (%s)",
                episode.name,
                episode.seed,
                episode.round_index,
                reason,
            )
            attempts.append(AttemptRecord(result.seconds, len(grasps), True, False, reason))
            consecutive += 1
            continue
        attempts.append(_execute(world, grasps, result.seconds))
        consecutive = 0 if attempts[-1].success else consecutive + 1


def _round_end(
    world: ClutterWorld,
    protocol: ClutterProtocol,
    attempts: list[AttemptRecord],
    consecutive: int,
) -> str | None:
    """Why the protocol ends the round before another attempt (None: it goes on)."""
    counted = sum(a.counted for a in attempts)
    if world.num_remaining == 0:
        return END_CLEARED
    if protocol.max_attempts is not None and counted >= protocol.max_attempts:
        return END_MAX_ATTEMPTS
    limit = protocol.max_consecutive_failures
    if limit is not None and consecutive >= limit:
        return END_CONSECUTIVE_FAILURES
    return None


def _plan(world: ClutterWorld, rng: np.random.Generator, episode: _Episode) -> PlannerResult:
    """One depth view of the world -> one planner call (its seed drawn from ``rng``)."""
    obs = world.observe()
    request = PlannerInput(
        points_scene=obs.points_world,
        depth_m=obs.depth,
        intrinsics=obs.intrinsics,
        T_scene_cam=obs.T_world_cam,
        seed=int(rng.integers(2**31)),
        scene_state=(
            scene_state(world, (episode.seed, episode.round_index)) if episode.privileged else None
        ),
    )
    return call_planner(episode.planner, request)


def _planner_error(result: PlannerResult) -> str | None:
    """The planner's error, or grasps outside the scene frame as one (None: usable grasps)."""
    if result.error is None and result.grasps.frame != "scene":
        return f"grasps are in frame {result.grasps.frame!r}, expected 'scene'"
    return result.error


def scene_state(world: ClutterWorld, episode: tuple[int, ...] | None = None) -> SceneState:
    """The PRIVILEGED true state of ``world`` (remaining objects, current poses) for oracles;
    ``episode`` names the round (``(seed, round)``).
    """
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
        depth_m=float(grasps.depth[0]),
        approach_touched=list(outcome.approach_objects),
        touch_part=outcome.approach_touch_part,
        touch_above_tips_m=(
            None
            if math.isnan(outcome.approach_touch_above_tips_m)
            else float(outcome.approach_touch_above_tips_m)
        ),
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


_Job = tuple[int, int]  # (seed, round)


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
    protocol: ClutterProtocol,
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
        protocol: the rules (conf/clutter/protocol/*.yaml: paper, vgn_pile, vgn_packed).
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
    out_dir = Path(out_dir)
    setup = _Setup(
        planner_factory,
        objects,
        protocol,
        gripper or GripperSpec(),
        world_config or ClutterWorldConfig(),
        out_dir,
    )
    done, todo = _finished_rounds(out_dir, protocol)
    if done:
        log.info(
            "resuming %s: %d of %d rounds done", protocol.name, len(done), len(done) + len(todo)
        )
    # round r of every seed before round r + 1 of any (each round is seeded by (seed, r), so
    # the order changes no result): a run stopped early has its rounds spread over the seeds
    todo.sort(key=lambda job: (job[1], job[0]))
    if todo:
        _play_rounds(setup, todo, worker_count(workers, len(todo)), progress, done)
    return _write_summary(out_dir, protocol, [done[k] for k in sorted(done)])


def _finished_rounds(
    out_dir: Path, protocol: ClutterProtocol
) -> tuple[dict[_Job, RoundRecord], list[_Job]]:
    """The rounds of ``protocol`` already in ``out_dir`` (job -> record) and those to play."""
    rules = {"name": protocol.name, **protocol.rules()}
    done: dict[_Job, RoundRecord] = {}
    todo: list[_Job] = []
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
    return done, todo


def _play_rounds(
    setup: _Setup, todo: list[_Job], n: int, progress: bool, done: dict[_Job, RoundRecord]
) -> None:
    """Play the rounds ``todo`` under a progress bar, in this process (``n`` <= 1) or in ``n``
    worker processes, adding their records to ``done``.
    """
    bar = tqdm(
        total=len(todo),
        desc=f"clutter {setup.protocol.name}",
        unit="round",
        dynamic_ncols=True,
        disable=not progress,
    )
    with bar:
        if n <= 1:
            _play_in_process(setup, todo, done, bar.update)
        else:
            _play_in_workers(setup, todo, n, done, bar.update)


def _play_in_process(
    setup: _Setup, todo: list[_Job], done: dict[_Job, RoundRecord], advance: Callable[[], object]
) -> None:
    """Play the rounds ``todo`` one after another in this process, in ``todo`` order."""
    _init_worker(setup)
    try:
        for job in todo:
            data = _play(job)
            done[job] = RoundRecord.from_dict(data)
            advance()
    finally:
        _WORKER.clear()


def _play_in_workers(
    setup: _Setup,
    todo: list[_Job],
    n: int,
    done: dict[_Job, RoundRecord],
    advance: Callable[[], object],
) -> None:
    """Play the rounds ``todo`` in ``n`` worker processes, recording them as they finish."""
    _check_picklable(setup)
    # workers end with the run (SIGTERM, Ctrl-C, kill -9 of this process)
    with process_pool(n, initializer=_init_worker, initargs=(setup,)) as pool:
        futures = {pool.submit(_play, job): job for job in todo}
        for future in as_completed(futures):
            done[futures[future]] = RoundRecord.from_dict(future.result())
            advance()


def _write_summary(
    out_dir: Path, protocol: ClutterProtocol, records: list[RoundRecord]
) -> ClutterSummary:
    """Summarize the rounds, write ``out_dir/summary.json`` and log the headline numbers."""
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
