"""Clutter-removal metrics of round records: success and completion rates per seed, mean, std."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspnet2.eval.clutter.protocol import PLANNER_ERROR, AttemptRecord, RoundRecord
from graspnet2.plain import to_plain
from graspnet2.sim.gripper_config import COLLISION_AT_PREGRASP

#: An approach that travelled less than this share of its planned distance stopped short.
FULL_APPROACH = 0.99
#: ``AttemptRecord.approach_touched``'s index of the ground.
GROUND = -1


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
        attempt_reasons: how many counted attempts had each outcome (``success``, ``missed``,
            ``slipped during the lift``, ``no grasps``, ...): where a planner loses its grasps.
        stopped_short: counted attempts whose fingers touched something before the planned
            depth (``approach_fraction`` below :data:`FULL_APPROACH`), successful or not: the
            single view hid what they met (a collision at the pre-grasp pose, before the
            approach, is not one: it has its own reason).
        stopped_short_by: those attempts by what their approach touched: ``"object"``,
            ``"ground"``, ``"ground and object"``, or ``"unrecorded"`` (records from before
            ``AttemptRecord.approach_touched``).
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
    attempt_reasons: dict[str, int] = field(default_factory=dict)
    stopped_short: int = 0
    stopped_short_by: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes None)."""
        return to_plain(dataclasses.asdict(self), nan_as_none=True)

    def metrics(self) -> dict[str, float]:
        """The headline numbers, for a pipeline's ``run(cfg) -> dict[str, float]``."""
        return {
            "clutter/success_rate": self.success_rate,
            "clutter/completion_rate": self.completion_rate,
            "clutter/success_rate_std": self.success_rate_std,
            "clutter/completion_rate_std": self.completion_rate_std,
            "clutter/planner_seconds": self.planner_seconds_mean,
        }


def _totals(records: Sequence[RoundRecord]) -> dict[str, Any]:
    """Counts and pooled rates of ``records`` (one seed's rounds, or all of them)."""
    att = sum(r.num_attempts for r in records)
    suc = sum(r.successes for r in records)
    obj = sum(r.objects for r in records)
    rem = sum(r.removed for r in records)
    return {
        "rounds": len(records),
        "attempts": att,
        "successes": suc,
        "objects": obj,
        "removed": rem,
        "success_rate": _rate(suc, att),
        "completion_rate": _rate(rem, obj),
    }


def is_short_approach(a: AttemptRecord) -> bool:
    """Whether ``a`` touched something before its planned depth (blocked at the pre-grasp
    pose, before it moved, is its own reason).
    """
    return (
        a.approach_fraction is not None
        and a.approach_fraction < FULL_APPROACH
        and a.reason != COLLISION_AT_PREGRASP
    )


def stopped_by(a: AttemptRecord) -> str:
    """What stopped a short approach: the ground, an object, both, or unrecorded."""
    touched = set(a.approach_touched or ())
    if not touched:
        return "unrecorded"
    if touched == {GROUND}:
        return "ground"
    return "ground and object" if GROUND in touched else "object"


def _attempt_counts(counted: Sequence[AttemptRecord]) -> tuple[dict[str, int], dict[str, int]]:
    """How counted attempts ended (every planner error under one key: their messages differ),
    and what stopped those that stopped short of full depth.
    """
    reasons = Counter(
        PLANNER_ERROR if a.reason.startswith(PLANNER_ERROR) else a.reason for a in counted
    )
    short = Counter(stopped_by(a) for a in counted if is_short_approach(a))
    return dict(reasons), dict(short)


def summarize(records: Sequence[RoundRecord]) -> ClutterSummary:
    """Success and completion rates of ``records`` (module docstring), per seed and pooled."""
    by_seed: dict[int, list[RoundRecord]] = {}
    for r in records:
        by_seed.setdefault(r.seed, []).append(r)
    per_seed = {seed: _totals(rs) for seed, rs in sorted(by_seed.items())}
    sr_mean, sr_std = _mean_std([s["success_rate"] for s in per_seed.values()])
    cr_mean, cr_std = _mean_std([s["completion_rate"] for s in per_seed.values()])
    times = [a.planner_seconds for r in records for a in r.attempts]
    ends: dict[str, int] = {}
    for r in records:
        ends[r.end_reason] = ends.get(r.end_reason, 0) + 1
    pooled = _totals(records)
    round_cr = [_rate(r.removed, r.objects) for r in records]
    reasons, short = _attempt_counts([a for r in records for a in r.attempts if a.counted])
    return ClutterSummary(
        protocol=",".join(sorted({r.protocol.get("name", "?") for r in records})),
        planner=",".join(sorted({r.planner for r in records})),
        rounds=len(records),
        attempts=pooled["attempts"],
        successes=pooled["successes"],
        objects=pooled["objects"],
        removed=pooled["removed"],
        fell_out=sum(len(r.fell_out) for r in records),
        success_rate=pooled["success_rate"],
        completion_rate=pooled["completion_rate"],
        completion_rate_round_mean=_mean_std(round_cr)[0],
        per_seed=per_seed,
        success_rate_mean=sr_mean,
        success_rate_std=sr_std,
        completion_rate_mean=cr_mean,
        completion_rate_std=cr_std,
        planner_seconds_mean=float(np.mean(times)) if times else float("nan"),
        planner_seconds_median=float(np.median(times)) if times else float("nan"),
        end_reasons=ends,
        attempt_reasons=reasons,
        stopped_short=sum(short.values()),
        stopped_short_by=short,
    )
