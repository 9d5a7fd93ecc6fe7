"""Simulated grasp trials in one fixed scene: every grasp starts from the same settled state.

A labelled dataset scene (objects and their poses ``T_world_obj``) is loaded into the clutter
simulator's physics (``sim/drop.py``: the same collision shapes, masses and friction as data
generation and clutter removal; no tote walls, as in clutter removal), settled once, and saved
with ``saveState``. Each :meth:`SceneTrials.execute` restores that state and runs the floating
gripper's attempt (``sim/gripper.py``: pre-grasp, approach, close, lift), so grasps are judged
independently, as the analytic check judges them (``eval/grasp_check.py``), and a grasp that
knocks the pile over cannot change the next one's scene.

The settling can move objects (those that leaned on a wall in data generation); the poses after
it are :attr:`SceneTrials.T_world_obj`, and a fair comparison with the analytic check uses those.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import field

import numpy as np

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.sim.drop import DropConfig, _TotePhysics
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.gripper import GraspOutcome, SimGripper, SimGripperConfig
from graspnet2.sim.gripper_config import at_world_timestep
from graspnet2.validation import checked, frozen_config


@frozen_config(SimConfigError)
class TrialConfig:
    """How a fixed scene is simulated (metres, seconds, newtons).

    Attributes:
        drop: physics of the objects (density, friction, timestep, solver); the same defaults
            as data generation and clutter removal.
        gripper: the simulated gripper's execution (run at ``drop``'s ``timestep_s``).
        settle_max_steps: physics steps of the one settling after loading (the recorded poses
            were settled with the tote walls, which are not here).
    """

    drop: DropConfig = field(default_factory=DropConfig)
    gripper: SimGripperConfig = field(default_factory=SimGripperConfig)
    settle_max_steps: int = checked(480, ge=0)

    def __post_init__(self) -> None:
        at_world_timestep(self.gripper, self.drop.timestep_s)  # a step it would not run at


class SceneTrials:
    """Grasp attempts in one scene, each from the same settled state (module docstring).

    Args:
        objects: the scene's object models (object frame = mesh frame).
        T_world_obj: (M, 4, 4) their poses, world frame (ground z = 0, metres).
        gripper: the gripper geometry and force limit.
        config: physics and execution settings.

    Use as a context manager (or call :meth:`close`) to free the physics client.
    """

    def __init__(
        self,
        objects: Sequence[ObjectMesh],
        T_world_obj: np.ndarray,
        gripper: GripperSpec,
        config: TrialConfig | None = None,
    ) -> None:
        self.config = config or TrialConfig()
        self.objects = list(objects)
        T = np.asarray(T_world_obj, dtype=np.float64).reshape(-1, 4, 4)
        if len(T) != len(self.objects) or not len(T):
            raise SimConfigError(f"{len(self.objects)} objects but {len(T)} poses")
        self._phys = _TotePhysics(self.config.drop)
        try:
            self._phys.remove_walls()
            for obj, pose in zip(self.objects, T, strict=True):
                self._phys.add(obj, pose)
            self.settled = self._phys.settle(self.config.settle_max_steps)
            step = at_world_timestep(self.config.gripper, self.config.drop.timestep_s)
            self.gripper = SimGripper(self._phys.client, gripper, step)
            self.T_world_obj = np.stack([self._phys.T_world_obj(i) for i in range(len(T))])
            self.displacement_m = np.linalg.norm(self.T_world_obj[:, :3, 3] - T[:, :3, 3], axis=1)
            self.masses_kg = np.array(
                [o.mass_kg(self.config.drop.density_kg_m3) for o in self.objects]
            )
            self._bodies = {self._phys.bodies[i]: i for i in range(len(T))}
            self._state = self._phys.client.saveState()
        except BaseException:
            self._phys.close()
            raise

    def __enter__(self) -> SceneTrials:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the physics client and delete its temporary files; no trial runs after."""
        self._phys.close()

    def execute(self, T_world_grasp: np.ndarray) -> GraspOutcome:
        """One attempt from the settled state; the scene is restored first.

        Args:
            T_world_grasp: (4, 4) grasp pose (fingertip midpoint, x = opening, z = approach).

        Returns:
            The outcome, ``held_object`` = the index of the held object in ``objects``.
        """
        T = np.asarray(T_world_grasp, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise SimConfigError(f"T_world_grasp must be a finite (4, 4) pose, got {T.shape}")
        client = self._phys.client
        client.restoreState(self._state)
        outcome = self.gripper.execute_grasp(T, object_bodies=set(self._bodies))
        if outcome.held_body is not None:
            outcome = dataclasses.replace(outcome, held_object=self._bodies[outcome.held_body])
        self.gripper.park()
        return outcome

    def moved(self, tolerance_m: float = 0.005) -> np.ndarray:
        """(M,) objects the settling moved by more than ``tolerance_m``."""
        if not math.isfinite(tolerance_m) or tolerance_m < 0:
            raise SimConfigError(f"tolerance_m must be >= 0, got {tolerance_m}")
        return self.displacement_m > tolerance_m
