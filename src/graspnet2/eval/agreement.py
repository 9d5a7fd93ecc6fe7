"""Agreement of the analytic grasp check with simulated execution (docs/evaluation.md).

For a test view, each planner's most confident grasps are judged twice in the same scene:

* by the analytic check of RAHP (:mod:`graspnet2.eval.judges.analytic`), with the labels' settings
  and with variants that change one assumption at a time (:data:`CHECK_VARIANTS`: the friction
  coefficient, the approach volume, the force-closure rule);
* by the clutter simulator (:class:`graspnet2.sim.trial.SceneTrials`): the floating gripper's
  pre-grasp, approach, close and lift, from the same settled state for every grasp.

Both use the poses after the simulator's settling (the view's planner input is the recorded
cloud; objects that moved more than 5 mm in the settling are flagged per grasp). One record
per grasp (:func:`study_view`); :mod:`graspnet2.eval.agreement_summary` pools them into
confusion matrices, each planner's precision under both judges and what the disagreements are
made of.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from graspnet2.data.schema import SceneSample
from graspnet2.eval.grasp_planner import GraspPlanner, call_planner
from graspnet2.eval.judges.analytic import (
    CheckScene,
    GraspCheck,
    GraspCheckConfig,
    GraspChecker,
    Outcome,
)
from graspnet2.eval.rahp import (
    LabelGrasps,
    RahpConfig,
    ViewPredictions,
    match_labels,
    planner_input,
    pr_curve,
    top_k_curve,
    view_metrics,
)
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh

log = logging.getLogger(__name__)

#: the simulator's effective Coulomb friction at the pads: pybullet multiplies the finger's
#: coefficient (SimGripperConfig.finger_lateral_friction, 1.0) by the object's (DropConfig
#: lateral_friction, 0.5)
SIM_PAD_FRICTION = 0.5


def _variant(config: GraspCheckConfig, **changes: Any) -> GraspCheckConfig:
    """``q_FIELD`` changes the quality config, ``c_FIELD`` the collision, ``k_FIELD`` the
    contact model.
    """
    part = {p: {k[2:]: v for k, v in changes.items() if k.startswith(p)} for p in "qck"}
    return dataclasses.replace(
        config,
        quality=dataclasses.replace(config.quality, **part["q"]),
        collision=dataclasses.replace(config.collision, **part["c"]),
        contacts=dataclasses.replace(config.contacts, **part["k"]),
    )


#: name -> how the variant changes the labels' check config. "labels" is RAHP's check.
CHECK_VARIANTS: dict[str, Callable[[GraspCheckConfig], GraspCheckConfig]] = {
    "labels": lambda c: c,
    # the simulator's pad friction instead of the labels' mu = 0.2
    "mu_sim": lambda c: _variant(c, q_mu=SIM_PAD_FRICTION),
    # force closure by the soft-finger Ferrari-Canny alone (no hard-contact antipodal test)
    "no_antipodal": lambda c: _variant(c, q_require_antipodal=False),
    # the approach volume only as long as the simulated pre-grasp distance (7 cm, not 10 cm)
    "approach_7cm": lambda c: _variant(c, c_approach_clearance_m=0.07),
    # compliant pads: rays within 3 mm of the first touch form the contact patch (the labels'
    # 0.5 mm puts the contact at a pad corner when a face is a few degrees off the pad, and
    # the contact line then slants out of the friction cones; a squeezed object turns flat
    # against the pads in the simulator)
    "pad_3mm": lambda c: _variant(c, k_pad_tolerance_m=0.003),
    "pad_3mm_mu_sim": lambda c: _variant(c, k_pad_tolerance_m=0.003, q_mu=SIM_PAD_FRICTION),
    "pad_3mm_mu_sim_approach_7cm": lambda c: _variant(
        c, k_pad_tolerance_m=0.003, q_mu=SIM_PAD_FRICTION, c_approach_clearance_m=0.07
    ),
    "no_antipodal_mu_sim": lambda c: _variant(c, q_require_antipodal=False, q_mu=SIM_PAD_FRICTION),
    # the calibrated gripper's pads turn a squeezed object flat against them from further off
    # (measured with the calibrated simulator: docs/evaluation.md)
    "pad_5mm_mu_sim": lambda c: _variant(c, k_pad_tolerance_m=0.005, q_mu=SIM_PAD_FRICTION),
    "pad_3mm_mu_sim_no_antipodal": lambda c: _variant(
        c, k_pad_tolerance_m=0.003, q_mu=SIM_PAD_FRICTION, q_require_antipodal=False
    ),
    "pad_5mm_mu_sim_no_antipodal": lambda c: _variant(
        c, k_pad_tolerance_m=0.005, q_mu=SIM_PAD_FRICTION, q_require_antipodal=False
    ),
    "pad_8mm_mu_sim_no_antipodal": lambda c: _variant(
        c, k_pad_tolerance_m=0.008, q_mu=SIM_PAD_FRICTION, q_require_antipodal=False
    ),
    "pad_12mm_mu_sim_no_antipodal": lambda c: _variant(
        c, k_pad_tolerance_m=0.012, q_mu=SIM_PAD_FRICTION, q_require_antipodal=False
    ),
}


def _pad_mu(pad_mm: int, mu: float, antipodal: bool) -> Callable[[GraspCheckConfig], Any]:
    return lambda c: _variant(
        c, k_pad_tolerance_m=pad_mm / 1000, q_mu=mu, q_require_antipodal=antipodal
    )


# A friction coefficient above the simulator's pad friction: its compliant pads hold a patch,
# not a point, and a squeezed object turns into the jaws, so grasps whose contact line leaves
# the mu = 0.5 cones still lift (docs/evaluation.md, the pooled study). "_antipodal" keeps
# the hard-contact antipodal test.
CHECK_VARIANTS |= {
    f"pad_{pad}mm_mu_{mu}{'_antipodal' if anti else ''}": _pad_mu(pad, mu, anti)
    for pad, mu, anti in (
        (5, 0.8, False),
        (8, 0.6, False),
        (8, 0.7, False),
        (8, 0.8, False),
        (8, 0.8, True),
        (8, 1.0, False),
        (12, 0.8, False),
        (12, 1.0, False),
    )
}


def top_grasps(grasps: Any, k: int | None) -> np.ndarray:
    """Indices of the planner's first ``k`` grasps, in its own order (what a robot executes
    first: the network's ``rank_by``, a baseline's score). Studies before 2026-12-25 took the
    ``k`` of highest ``category_prob`` instead, which for the network (ranked by P_category x
    its rotation confidence) is another set.
    """
    order = np.arange(len(grasps))
    return order if k is None else order[: int(k)]


def study_view(
    sample: SceneSample,
    planners: dict[str, GraspPlanner],
    objects: list[ObjectMesh],
    gripper: GripperSpec,
    check_config: GraspCheckConfig,
    trials_factory: Callable[[list[ObjectMesh], np.ndarray], Any],
    top_k: int | None = 10,
    rahp_config: RahpConfig | None = None,
    variants: Iterable[str] = tuple(CHECK_VARIANTS),
    sources: Callable[[np.ndarray], dict[str, GraspSet]] | None = None,
) -> dict[str, Any]:
    """The grasp records of one view (see the module docstring).

    Args:
        sample: the test view (its observed cloud is each planner's input, as in RAHP).
        planners: name -> planner.
        objects: the scene's object models, in ``sample.object_names`` order.
        gripper: the dataset's gripper.
        check_config: the labels' check settings (:func:`labelling_from_dataset`).
        trials_factory: ``(objects, T_world_obj) -> SceneTrials`` (a context manager).
        top_k: grasps per planner, most confident first (None: all).
        rahp_config: the planner input settings (RAHP's defaults).
        variants: names of :data:`CHECK_VARIANTS` to record.
        sources: privileged grasp sources beside the planners: ``T_world_obj`` (the settled
            poses) -> name -> grasps, every one studied
            (:func:`graspnet2.eval.label_candidates.label_sources`).

    Returns:
        JSON-able: ``records`` (one dict per grasp), ``T_world_obj`` (the settled poses both
        judges used, (M, 4, 4) as lists) and ``moved`` (objects the settling moved > 5 mm).
    """
    rahp_config = rahp_config or RahpConfig()
    T_recorded = np.asarray(sample.meta["T_world_obj"], dtype=np.float64)
    records: list[dict[str, Any]] = []
    with trials_factory(objects, T_recorded) as trials:
        scene = CheckScene(tuple(objects), trials.T_world_obj, sample.scene_id)
        checkers = {
            v: GraspChecker(scene, gripper, CHECK_VARIANTS[v](check_config)) for v in variants
        }
        moved = trials.moved(0.005)
        labels = LabelGrasps.from_sample(sample, rahp_config)
        matches: dict[str, dict[str, list]] = {}
        for name, grasps, seconds, k in _planned(
            sample, planners, rahp_config, top_k, sources, trials.T_world_obj
        ):
            idx = top_grasps(grasps, k)
            if not len(idx):
                continue
            chosen = grasps[idx]
            studied = _Studied(
                sample, name, seconds, chosen, {v: c.check(chosen) for v, c in checkers.items()}
            )
            outcomes = _execute_and_record(studied, trials, moved, records)
            judged = {**studied.checks, "sim": _sim_check(outcomes)}
            matches[name] = _label_matches(labels, chosen, judged, rahp_config)
        settled = np.round(trials.T_world_obj, 6).tolist()
    return _view_result(records, settled, moved, labels, matches)


@dataclasses.dataclass(frozen=True)
class _Studied:
    """One planner's studied grasps in a view and their analytic checks (variant -> check)."""

    sample: SceneSample
    planner: str
    planner_seconds: float
    chosen: GraspSet
    checks: dict[str, GraspCheck]


def _execute_and_record(
    studied: _Studied, trials: Any, moved: np.ndarray, records: list[dict[str, Any]]
) -> list[Any]:
    """Execute the studied grasps in rank order, appending one record each; their outcomes."""
    outcomes = []
    for rank in range(len(studied.chosen)):
        t0 = time.perf_counter()
        outcome = trials.execute(studied.chosen.poses[rank])
        seconds = time.perf_counter() - t0
        outcomes.append(outcome)
        records.append(_grasp_record(studied, rank, trials.masses_kg, moved, outcome, seconds))
    return outcomes


def _grasp_record(
    studied: _Studied,
    rank: int,
    masses_kg: np.ndarray,
    moved: np.ndarray,
    outcome: Any,
    sim_seconds: float,
) -> dict[str, Any]:
    """The JSON record of one studied grasp: both judges' verdicts and what they saw."""
    chosen, checks = studied.chosen, studied.checks
    first = checks["labels"] if "labels" in checks else next(iter(checks.values()))
    obj = int(first.object_index[rank])
    return {
        "planner": studied.planner,
        "scene_id": studied.sample.scene_id,
        "view_index": int(studied.sample.view_index),
        "rank": rank,
        "confidence": float(chosen.category_prob[rank]),
        "depth_m": float(chosen.depth[rank]),
        "T_world_grasp": np.round(chosen.poses[rank], 6).tolist(),
        "planner_seconds": studied.planner_seconds,
        "check": {v: Outcome(int(c.outcome[rank])).name.lower() for v, c in checks.items()},
        "q_c": float(first.q_c[rank]),
        "object_index": obj,
        "object_mass_kg": float(masses_kg[obj]) if obj >= 0 else None,
        "object_moved": bool(moved[obj]) if obj >= 0 else None,
        "sim": {
            "success": bool(outcome.success),
            "reason": outcome.reason,
            "held_object": outcome.held_object,
            "held_mass_kg": None
            if outcome.held_object is None
            else float(masses_kg[outcome.held_object]),
            "approach_fraction": float(outcome.approach_fraction),
            "finger_gap_m": float(outcome.finger_gap_m),
            "pregrasp_contacts": len(outcome.pregrasp_contacts),
            "seconds": sim_seconds,
        },
    }


def _label_matches(
    labels: LabelGrasps,
    chosen: GraspSet,
    judged: dict[str, GraspCheck],
    rahp_config: RahpConfig,
) -> dict[str, list[float | None]]:
    """Judge -> the confidence at which each label is found by the chosen grasps (None: not)."""
    return {
        j: [
            None if not np.isfinite(c) else float(c)
            for c in match_labels(labels, chosen, check, rahp_config)
        ]
        for j, check in judged.items()
    }


def _view_result(
    records: list[dict[str, Any]],
    settled: list,
    moved: np.ndarray,
    labels: LabelGrasps,
    matches: dict[str, dict[str, list]],
) -> dict[str, Any]:
    """The JSON-able view: its grasp records, settled scene, labels and label matches."""
    return {
        "records": records,
        "T_world_obj": settled,
        "moved": moved.tolist(),
        "num_labels": len(labels),
        "labels": {
            "points": np.round(labels.points, 6).tolist(),
            "approach": np.round(labels.approach, 6).tolist(),
            "opening": np.round(labels.opening, 6).tolist(),
            "object_index": labels.object_index.tolist(),
        },
        "label_confidence": matches,
    }


def _planned(
    sample: SceneSample,
    planners: dict[str, GraspPlanner],
    rahp_config: RahpConfig,
    top_k: int | None,
    sources: Callable[[np.ndarray], dict[str, GraspSet]] | None,
    T_world_obj: np.ndarray,
) -> Iterable[tuple[str, GraspSet, float, int | None]]:
    """(name, grasps, planning seconds, how many to study) of each planner, then each source."""
    for name, planner in planners.items():
        result = call_planner(planner, planner_input(sample, rahp_config))
        if not result.ok:
            log.warning("%s on %s: %s", name, sample.key, result.error)
        yield name, result.grasps, float(result.seconds), top_k
    if sources is not None:
        t0 = time.perf_counter()
        drawn = sources(T_world_obj)
        seconds = (time.perf_counter() - t0) / max(1, len(drawn))
        for name, grasps in drawn.items():
            yield name, grasps, seconds, None


def _sim_check(outcomes: list[Any]) -> GraspCheck:
    """Simulated outcomes as a :class:`GraspCheck` (positive = lifted; object = the held one)."""
    ok = np.array([o.success for o in outcomes], bool)
    held = np.array([-1 if o.held_object is None else int(o.held_object) for o in outcomes])
    K = len(ok)
    outcome = np.where(ok, Outcome.POSITIVE, Outcome.NO_OBJECT).astype(np.int8)
    return GraspCheck(np.zeros(K, bool), held, ok * 1.0, ok * 1.0, np.zeros(K), outcome)


def judge_curves(
    views: list[dict[str, Any]], targets: tuple[float, ...] = (0.99, 0.95, 0.9)
) -> dict[str, Any]:
    """RAHP-style numbers per planner and judge from study views (their top-k grasps only).

    Precision pools the recorded grasps whose confidence is above a threshold (positive =
    the judge's verdict: a check variant, or "sim" for the simulated lift); recall = the
    views' visible labels found by a positive grasp of the same object within RAHP's
    tolerances. Beside the pooled sweep, the view-averaged readings of
    :mod:`graspnet2.eval.rahp.views` (``view_recall_at_pNN`` etc.) and ``top_k``: recall at
    the first target against the grasps kept per view (1 .. the most recorded). Returns
    planner -> judge -> {recall_at_pNN, average_precision, ...}.
    """
    out: dict[str, Any] = {}
    planners = sorted({r["planner"] for v in views for r in v["records"]})
    judges = sorted({j for v in views for m in v.get("label_confidence", {}).values() for j in m})
    for name in planners:
        out[name] = {}
        for judge in judges:
            per_view = []
            for v in views:
                rs = [r for r in v["records"] if r["planner"] == name]
                found = v.get("label_confidence", {}).get(name, {}).get(judge)
                per_view.append(
                    ViewPredictions.of(
                        [r["confidence"] for r in rs],
                        [
                            r["sim"]["success"]
                            if judge == "sim"
                            else r["check"][judge] == "positive"
                            for r in rs
                        ],
                        found or [None] * int(v.get("num_labels", 0)),
                    )
                )
            conf = np.concatenate([p.confidence for p in per_view])
            pos = np.concatenate([p.positive for p in per_view])
            curve = pr_curve(conf, pos, np.concatenate([p.label_confidence for p in per_view]))
            m: dict[str, Any] = {
                "grasps": len(conf),
                "positive": int(np.sum(pos)),
                "labels": int(sum(len(p.label_confidence) for p in per_view)),
                "average_precision": _none_if_nan(curve.average_precision()),
                # the best precision at a threshold that finds any label: why a level is missed
                "best_precision_found": _none_if_nan(
                    float(np.max(curve.precision[curve.recall > 0]))
                    if np.any(curve.recall > 0)
                    else float("nan")
                ),
            }
            for t in targets:
                recall, threshold, _ = curve.recall_at_precision(t)
                m[f"recall_at_p{round(100 * t)}"] = _none_if_nan(recall)
                m[f"threshold_at_p{round(100 * t)}"] = threshold
            m.update(view_metrics(per_view, targets))
            most = max((len(p.confidence) for p in per_view), default=0)
            m["top_k"] = top_k_curve(per_view, range(1, most + 1), targets[0])
            out[name][judge] = m
    return out


def _none_if_nan(value: float) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


def recheck(
    view: dict[str, Any],
    objects: list[ObjectMesh],
    gripper: GripperSpec,
    check_config: GraspCheckConfig,
    variants: Iterable[str] = tuple(CHECK_VARIANTS),
    rahp_config: RahpConfig | None = None,
) -> dict[str, Any]:
    """The view with every check variant (and its label matches) recomputed from the stored
    grasp poses, labels and settled scene (no planning, no simulation): new variants for an
    existing study.
    """
    rahp_config = rahp_config or RahpConfig()
    scene = CheckScene(tuple(objects), np.asarray(view["T_world_obj"], dtype=np.float64))
    records = view["records"]
    if not records:
        return view
    stored = view.get("labels")
    labels = None
    if stored is not None:
        labels = LabelGrasps(
            points=np.asarray(stored["points"], float).reshape(-1, 3),
            approach=np.asarray(stored["approach"], float).reshape(-1, 3),
            opening=np.asarray(stored["opening"], float).reshape(-1, 3),
            object_index=np.asarray(stored["object_index"], np.int64),
            num_scene=int(view.get("num_labels", 0)),
        )
    variants = tuple(variants)
    for r in records:  # the recheck's variants replace the stored ones (the sim judge stays)
        r["check"] = {}
    view["label_confidence"] = {
        name: {j: found for j, found in judged.items() if j == "sim"}
        for name, judged in view.get("label_confidence", {}).items()
    }
    for name in sorted({r["planner"] for r in records}):
        rs = [r for r in records if r["planner"] == name]
        T = np.asarray([r["T_world_grasp"] for r in rs], dtype=np.float64)
        predicted = _PosedGrasps(
            T, np.array([r["depth_m"] for r in rs]), np.array([r["confidence"] for r in rs])
        )
        for v in variants:
            check = GraspChecker(scene, gripper, CHECK_VARIANTS[v](check_config)).check(T)
            for r, o in zip(rs, check.outcome, strict=True):
                r["check"][v] = Outcome(int(o)).name.lower()
            if labels is not None:
                found = match_labels(labels, predicted, check, rahp_config)  # type: ignore[arg-type]
                view.setdefault("label_confidence", {}).setdefault(name, {})[v] = [
                    None if not np.isfinite(c) else float(c) for c in found
                ]
    return view


class _PosedGrasps:
    """What :func:`match_labels` reads of a grasp set, rebuilt from poses (metres)."""

    def __init__(self, T: np.ndarray, depth: np.ndarray, confidence: np.ndarray) -> None:
        self.approach = -T[:, :3, 2]
        self.opening = T[:, :3, 0]
        self.points = T[:, :3, 3] + depth[:, None] * self.approach
        self.category_prob = confidence
