"""RAHP's judge by simulated execution: each grasp is executed, not checked analytically.

``evaluate.py rahp.judge=sim`` (docs/evaluation.md) replaces the analytic check of
:mod:`graspnet2.eval.judges.analytic` by the clutter simulator's floating gripper
(:class:`graspnet2.sim.trial.SceneTrials`: the view's objects in their recorded poses, settled
once without the tote walls, every grasp from that same settled state): a grasp is positive
when it lifts an object, and the held object is the one its label match must be on. It is the
simulated judge of the agreement study, inside RAHP.

A failed execution is recorded with the analytic check's nearest outcome: a contact at the
pre-grasp or during the approach -> ``COLLISION``; nothing between the fingers after the lift
-> ``NO_OBJECT`` (a miss); an object touched by both fingers but not lifted, or lost during the
lift -> ``NO_FORCE_CLOSURE``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from graspnet2.data.schema import SceneSample
from graspnet2.eval.judges.analytic import GraspCheck, Outcome
from graspnet2.eval.judges.scenes import SceneBuilder
from graspnet2.sim.gripper import (
    COLLISION_AT_PREGRASP,
    COLLISION_DURING_APPROACH,
    NOT_LIFTED,
    SLIPPED,
    GraspOutcome,
)
from graspnet2.sim.trial import SceneTrials, TrialConfig

#: gripper outcome reason -> the :class:`Outcome` a failure is recorded as
_REASONS = {
    COLLISION_AT_PREGRASP: Outcome.COLLISION,
    COLLISION_DURING_APPROACH: Outcome.COLLISION,
    NOT_LIFTED: Outcome.NO_FORCE_CLOSURE,
    SLIPPED: Outcome.NO_FORCE_CLOSURE,
}


def outcomes_as_check(outcomes: Sequence[GraspOutcome]) -> GraspCheck:
    """Simulated outcomes as a :class:`GraspCheck` (positive = lifted; ``object_index`` = the
    held object, -1 when none; ``q_c`` and ``score`` 1 for a lift, else 0).
    """
    ok = np.array([o.success for o in outcomes], bool)
    held = np.array(
        [-1 if o.held_object is None else int(o.held_object) for o in outcomes], np.int64
    )
    outcome = np.array(
        [
            Outcome.POSITIVE if o.success else _REASONS.get(o.reason, Outcome.NO_OBJECT)
            for o in outcomes
        ],
        np.int8,
    )
    K = len(ok)
    collides = outcome == Outcome.COLLISION
    return GraspCheck(collides, held, ok * 1.0, ok * 1.0, np.zeros(K), outcome)


class SimulatedScene:
    """The simulated judge of one scene: :meth:`check` executes grasps in it."""

    def __init__(self, trials: SceneTrials) -> None:
        self.trials = trials

    def check(self, grasps: Any) -> GraspCheck:
        """Execute every grasp of ``grasps`` (a :class:`GraspSet` or (K, 4, 4) poses) from the
        settled scene.
        """
        poses = np.asarray(getattr(grasps, "poses", grasps), dtype=np.float64).reshape(-1, 4, 4)
        return outcomes_as_check([self.trials.execute(T) for T in poses])


class SimulatedCheck:
    """RAHP's judge by execution (module docstring), built like :class:`SceneBuilder`'s
    checkers: :meth:`checker` gives the judge of a sample's scene; the simulated scene of the
    last scene is reused for its other views (one settling per scene).

    Args:
        builder: where the scene objects come from (the dataset's object set and gripper).
        config: physics and execution settings (the clutter simulator's defaults).

    Use as a context manager (or call :meth:`close`) to free the physics client.
    """

    def __init__(self, builder: SceneBuilder, config: TrialConfig | None = None) -> None:
        self.builder = builder
        self.config = config or TrialConfig()
        self._last: tuple[tuple, SimulatedScene] | None = None

    def checker(self, sample: SceneSample) -> SimulatedScene:
        """The simulated scene of ``sample`` (its objects in their recorded poses, settled)."""
        T = np.asarray(sample.meta["T_world_obj"], dtype=np.float64)
        key = (sample.scene_id, tuple(sample.object_names), T.tobytes())
        if self._last is None or self._last[0] != key:
            self.close()
            objects = [self.builder.load(n) for n in sample.object_names]
            trials = SceneTrials(objects, T, self.builder.gripper, self.config)
            self._last = (key, SimulatedScene(trials))
        return self._last[1]

    def close(self) -> None:
        """Close the cached simulated scene (its physics connection); the next check reopens."""
        if self._last is not None:
            self._last[1].trials.close()
            self._last = None

    def __enter__(self) -> SimulatedCheck:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
