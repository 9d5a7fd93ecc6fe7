"""The simulated gripper runs at its world's physics step: a step set on the gripper alone
would be dropped without a word, so it is refused naming the key to set."""

from __future__ import annotations

import pytest

from graspnet2.sim.clutter_world import ClutterWorldConfig
from graspnet2.sim.drop import DropConfig
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.gripper_config import DEFAULT_TIMESTEP_S, SimGripperConfig, at_world_timestep
from graspnet2.sim.trial import TrialConfig


def test_the_gripper_takes_the_worlds_step() -> None:
    assert DropConfig().timestep_s == SimGripperConfig().timestep_s == DEFAULT_TIMESTEP_S
    # a world at another step: the default gripper follows it
    assert at_world_timestep(SimGripperConfig(), 1 / 480).timestep_s == 1 / 480
    # a gripper set to the world's step is the same gripper
    same = SimGripperConfig(timestep_s=1 / 480, finger_force_n=20.0)
    assert at_world_timestep(same, 1 / 480) == same


def test_a_step_set_on_the_gripper_alone_is_refused() -> None:
    lone = SimGripperConfig(timestep_s=1 / 1000)
    with pytest.raises(SimConfigError, match=r"gripper.timestep_s=0.001 s is not used.*drop"):
        at_world_timestep(lone, DEFAULT_TIMESTEP_S)
    with pytest.raises(SimConfigError, match="gripper.timestep_s=0.001"):
        ClutterWorldConfig(gripper=lone)
    with pytest.raises(SimConfigError, match="gripper.timestep_s=0.001"):
        TrialConfig(gripper=lone)
    # set on both, it is the world's step: accepted
    both = ClutterWorldConfig(gripper=lone, drop=DropConfig(timestep_s=1 / 1000))
    assert both.gripper.timestep_s == both.drop.timestep_s
