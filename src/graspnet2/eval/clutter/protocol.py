"""Clutter-removal protocols (paper, VGN pile/packed) and the records of attempts and rounds."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspnet2.eval.errors import EvaluationError
from graspnet2.sim.clutter_world import SCENE_KINDS
from graspnet2.validation import checked, frozen_config, spec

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


# ------------------------------------------------------------------------------- protocols
@frozen_config(EvaluationError, prefix="protocol {self.name}: ", coerce=True)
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

    name: str = field(metadata=spec(nonempty=True))
    num_objects: int = field(metadata=spec(ge=1))
    scene: str = checked("pile", choices=SCENE_KINDS)
    max_attempts: int | None = checked(None, ge=1)
    max_consecutive_failures: int | None = checked(None, ge=1)
    rounds: int = checked(1, ge=0)
    seeds: tuple[int, ...] = checked((0,), nonempty=True, distinct=True)
    end_on_no_grasps: bool = False

    def __post_init__(self) -> None:
        if self.max_attempts is None and self.max_consecutive_failures is None:
            raise EvaluationError(
                f"protocol {self.name}: set max_attempts or max_consecutive_failures, or a "
                "planner that always fails would never end its round"
            )

    def replace(self, **changes: Any) -> ClutterProtocol:
        """A copy with some fields changed (e.g. fewer rounds for a quick run)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form that round records store (``seeds`` as a list)."""
        d = dataclasses.asdict(self)
        d["seeds"] = list(self.seeds)
        return d

    def rules(self) -> dict[str, Any]:
        """The fields that make rounds comparable (everything but ``rounds`` and ``seeds``)."""
        d = self.to_dict()
        d.pop("rounds")
        d.pop("seeds")
        return d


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
        depth_m: the executed grasp's approach depth d past its grasp point (eq. 4), metres
            (None when nothing was executed or the record is older than this field).
        approach_touched: what the approach touched (the contacts that stopped it): object
            indices of the round, -1 for the ground; empty when it went the whole way or was
            blocked at the pre-grasp pose (``reason``), None when
            nothing was executed or the record is older than this field.
        touch_part / touch_above_tips_m: the gripper part (``"finger"``, ``"palm"``) of the
            approach contact nearest the planned fingertips and its height above them, metres
            (None: nothing touched, nothing executed, or an older record).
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
    depth_m: float | None = None
    approach_touched: list[int] | None = None
    touch_part: str | None = None
    touch_above_tips_m: float | None = None

    @property
    def executed(self) -> bool:
        """Whether a grasp was executed (False when the planner gave none or failed)."""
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
        """The attempts that count towards the success rate."""
        return sum(a.counted for a in self.attempts)

    @property
    def successes(self) -> int:
        """The successful attempts among the counted ones."""
        return sum(a.success for a in self.attempts if a.counted)

    def to_dict(self) -> dict[str, Any]:
        """The round's JSON form, tagged with the round record format and version."""
        d = dataclasses.asdict(self)
        return {"format": ROUND_FORMAT, "version": ROUND_VERSION, **d}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RoundRecord:
        """The record :meth:`to_dict` wrote (unknown keys ignored, another format an error)."""
        if data.get("format") != ROUND_FORMAT:
            raise EvaluationError(f"not a clutter round record (format {data.get('format')!r})")
        fields_ = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in fields_}
        values["attempts"] = [AttemptRecord(**a) for a in data["attempts"]]
        return cls(**values)

    @classmethod
    def load(cls, path: str | Path) -> RoundRecord:
        """The record of a round's JSON file (EvaluationError when unreadable or malformed)."""
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise EvaluationError(f"cannot read clutter round {path}: {exc}") from exc
