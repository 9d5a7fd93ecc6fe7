"""The one grasp-planner interface of every evaluation: an observation in, ranked grasps out.

A grasp planner is an evaluated grasp policy (the ``grasp_planner`` config group); label
generation, which makes the training labels, is :mod:`graspnet2.labelling` (the ``labelling``
group of datagen).

A planner is any callable ``planner(observation: PlannerInput) -> GraspSet`` (VGN's
``grasp_plan_fn``): the network (:class:`NetworkPlanner`) and the sampling baselines plug into
the same RAHP and clutter-removal loops. Conventions of the returned :class:`GraspSet`:

* scene frame (z up, ground at z = 0, the tote centre at the origin: the training frame);
* sorted best first (the grasp a robot would execute is ``grasps[0]``);
* ``category_prob`` is the planner's confidence that a grasp succeeds, the value RAHP sweeps a
  threshold over (the network's P_category; a baseline's classifier probability);
* a planner returns all the grasps it would consider (the loops threshold and truncate).

**Privileged state (oracles only).** A planner whose ``needs_scene_state`` attribute is True
(:func:`needs_scene_state`) also receives :attr:`PlannerInput.scene_state`: the simulator's
true objects and current poses. Only the clutter-removal loop provides it; no real robot has
it, so a planner that reads it measures a ceiling (the label oracle,
:mod:`graspnet2.eval.oracle`), never a perception planner.

:func:`call_planner` runs one call and turns an exception into a logged, failed result, so a
broken planner costs an attempt, never the evaluation run.
"""

from __future__ import annotations

import logging
import time
import traceback
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.objects import ObjectMesh
from graspnet2.validation import frozen_config, spec

if TYPE_CHECKING:  # for the annotation only: inference (and torch) load when a network plans
    from graspnet2.inference.predictor import GraspPredictor

log = logging.getLogger(__name__)


@frozen_config(ValueError, coerce=True, eq=False)
class SceneState:
    """PRIVILEGED ground truth of a simulated scene, for oracle planners only.

    Attributes:
        objects: the objects still in the scene, as the simulator loaded them (meshes in their
            object frames, metres); objects already removed are not listed.
        T_scene_obj: (K, 4, 4) their current poses in the scene frame.
        indices: (K,) their indices in the round's object list.
        episode: identifies the round (e.g. ``(seed, round)``), so a planner with memory
            knows when a new scene starts; None when unknown.
    """

    objects: tuple[ObjectMesh, ...] = field(metadata=spec(shape=("K",)))
    T_scene_obj: np.ndarray = field(metadata=spec(shape=("K", 4, 4)))
    indices: tuple[int, ...] = field(metadata=spec(shape=("K",), ge=0))
    episode: tuple[int, ...] | None = None

    def __len__(self) -> int:
        return len(self.objects)


def needs_scene_state(planner: object) -> bool:
    """Whether ``planner`` asks for the privileged :class:`SceneState` (an oracle)."""
    return getattr(planner, "needs_scene_state", False) is True


@frozen_config(ValueError, coerce=True, eq=False)
class PlannerInput:
    """What a planner observes (one camera view of a scene).

    Attributes:
        points_scene: (N, 3) float64 cloud, metres, scene frame (z up, ground z = 0).
        depth_m: (H, W) float depth image in metres (0 or NaN = no return), or None.
        intrinsics: the camera of ``depth_m`` (None without a depth image).
        T_scene_cam: (4, 4) camera pose in the scene frame, OpenCV axes, or None.
        seed: seeds a sampling planner's generator for this call.
        scene_state: PRIVILEGED: the true scene, set only for planners with
            ``needs_scene_state = True`` (oracles) by loops that simulate; None otherwise.
    """

    # NaNs are the planners' to handle (a depth cloud may carry them)
    points_scene: np.ndarray = field(metadata=spec(shape=("N", 3), finite=False))
    depth_m: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None
    T_scene_cam: np.ndarray | None = field(default=None, metadata=spec(shape=(4, 4)))
    seed: int = 0
    scene_state: SceneState | None = None

    def __post_init__(self) -> None:
        if self.depth_m is not None and self.intrinsics is None:
            raise ValueError("a depth image needs its intrinsics")


@runtime_checkable
class GraspPlanner(Protocol):
    """``planner(observation) -> GraspSet`` (conventions in the module docstring)."""

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """The ranked grasps of one observation (scene frame, see the module docstring)."""
        ...


@dataclass(frozen=True, eq=False)
class PlannerResult:
    """One planner call.

    Attributes:
        grasps: the ranked grasps (empty when the call failed).
        seconds: wall-clock time of the call.
        error: ``None``, or the exception the planner raised, as ``"Type: message"``.
    """

    grasps: GraspSet
    seconds: float
    error: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the planner returned without raising."""
        return self.error is None


def call_planner(planner: GraspPlanner, observation: PlannerInput) -> PlannerResult:
    """Run ``planner`` once; an exception or a wrong return type becomes a logged failure."""
    t0 = time.perf_counter()
    try:
        grasps = planner(observation)
        if not isinstance(grasps, GraspSet):
            raise TypeError(f"a planner must return a GraspSet, got {type(grasps).__name__}")
    except Exception as exc:  # noqa: BLE001 (a planner bug must not end the evaluation)
        seconds = time.perf_counter() - t0
        log.warning("planner %s failed: %s\n%s", planner_name(planner), exc, traceback.format_exc())
        return PlannerResult(GraspSet.empty(), seconds, f"{type(exc).__name__}: {exc}")
    return PlannerResult(grasps, time.perf_counter() - t0)


def planner_name(planner: object) -> str:
    """``planner.name`` when it has one, else its type's name."""
    name = getattr(planner, "name", None)
    return name if isinstance(name, str) and name else type(planner).__name__


class NetworkPlanner:
    """The end-to-end network as a planner: :meth:`GraspPredictor.predict` on the cloud.

    Args:
        predictor: a :class:`graspnet2.inference.GraspPredictor`. For RAHP give it a low
            ``category_threshold`` (evaluate.py's ``rahp.sweep_threshold``) so the sweep sees
            the whole precision-recall curve; for execution its calibrated threshold.
        name: the name in reports.
    """

    def __init__(self, predictor: GraspPredictor, name: str = "graspnet2") -> None:
        self.predictor = predictor
        self.name = name

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str,
        name: str = "graspnet2",
        trust_checkpoint: bool = False,
        predictor: dict[str, Any] | None = None,
        torch_threads: int | None = None,
    ) -> NetworkPlanner:
        """The planner of a train.py checkpoint (conf/grasp_planner/network.yaml).

        Args:
            checkpoint: the ``.ckpt`` file (its network and predictor settings travel with it).
            name: the name in reports.
            trust_checkpoint: read a checkpoint that is not plain tensors (see
                :meth:`GraspPredictor.from_checkpoint`'s ``trusted``).
            predictor: keyword arguments of :meth:`GraspPredictor.from_checkpoint` (``preset``
                and PredictorConfig fields, nested settings as their dataclasses).
            torch_threads: torch intra-op threads of this process (one per evaluation worker).
        """
        from graspnet2.inference.predictor import GraspPredictor

        set_torch_threads(torch_threads)
        net = GraspPredictor.from_checkpoint(
            checkpoint, trusted=trust_checkpoint, **dict(predictor or {})
        )
        return cls(net, name=name)

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """The predictor's grasps on the observed cloud (scene frame)."""
        return self.predictor.predict(observation.points_scene)


def set_torch_threads(threads: int | None) -> None:
    """``torch.set_num_threads(threads)`` unless ``threads`` is None or 0 (torch's default)."""
    if threads:
        import torch

        torch.set_num_threads(int(threads))
