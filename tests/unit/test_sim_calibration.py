"""The simulated gripper judges like physics (sim/calibration.py; the full suite is
bench/sim_calibration.py): a sample of good grasps lifts with the set squeeze at every finger
speed and without the pads sinking in, bad grasps fail, and failures are told apart."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.sim import SimConfigError
from graspnet2.sim.calibration import (
    CalibrationConfig,
    CalibrationObject,
    bad_grasp,
    good_grasp,
    run_trial,
)
from graspnet2.sim.gripper import MISSED, NOT_LIFTED, SLIPPED, SimGripperConfig

SPEC = GripperSpec()  # the paper's 60 mm gripper, 40 N


def config(speed: float = 0.04, force: float = 40.0) -> CalibrationConfig:
    base = CalibrationConfig(force_n=force)
    return dataclasses.replace(
        base, gripper=dataclasses.replace(base.gripper, finger_speed_m_s=speed)
    )


@pytest.mark.parametrize("speed", [0.01, 0.1])
@pytest.mark.parametrize(
    "shape, width, mass, direction",
    [
        ("box", 0.035, 0.005, "top"),  # 5 g: the pads used to sink 8.9 mm into these
        ("cylinder", 0.02, 0.005, "side"),
        ("sphere", 0.05, 0.5, "top"),
        ("box", 0.05, 0.2, "side"),
    ],
)
def test_good_grasps_lift_with_the_set_squeeze(shape, width, mass, direction, speed) -> None:
    obj = CalibrationObject(shape, width, mass)
    cfg = config(speed)
    grasp = good_grasp(obj, direction, np.random.default_rng(3), cfg)
    outcome = run_trial(obj, grasp, SPEC, cfg).outcome
    assert outcome.success, outcome.reason
    # the squeeze is the set force (it used to be 2-23 N by finger speed, whatever the force)
    assert outcome.squeeze_n == pytest.approx(40.0, rel=0.10)
    assert outcome.penetration_m < 0.001


def test_slow_fingers_reach_the_object_before_the_squeeze() -> None:
    """At 0.01 m/s the Franka Hand's 40 mm travel takes 960 steps: a fixed 300-step cap
    switched to force control 12 mm short of a 20 mm box, and the ramping 70 N drove the
    fingers into it (0.4-1.4 mm deep); closing now covers the travel and they stay < 0.2 mm."""
    from graspnet2.pipelines.paths import CONFIG_DIR

    franka = GripperSpec.from_yaml(CONFIG_DIR / "gripper" / "franka_panda.yaml")
    obj = CalibrationObject("box", 0.02, 0.005)
    cfg = config(0.01, franka.max_grip_force_n)
    rng = np.random.default_rng(0)
    for _ in range(2):
        outcome = run_trial(obj, good_grasp(obj, "side", rng, cfg, franka), franka, cfg).outcome
        assert outcome.success, outcome.reason
        assert outcome.penetration_m < 0.0002


def test_the_squeeze_follows_the_set_force_not_the_speed() -> None:
    obj = CalibrationObject("box", 0.035, 0.05)
    squeezes = []
    for force in (20.0, 70.0):
        cfg = config(0.04, force)
        grasp = good_grasp(obj, "top", np.random.default_rng(0), cfg)
        squeezes.append(run_trial(obj, grasp, SPEC, cfg).outcome.squeeze_n)
    assert squeezes[0] == pytest.approx(20.0, rel=0.10)
    assert squeezes[1] == pytest.approx(70.0, rel=0.10)


def test_fingertips_above_a_spheres_equator_fail() -> None:
    obj = CalibrationObject("sphere", 0.05, 0.05)
    cfg = config()
    for seed in range(2):
        grasp = bad_grasp(obj, "bad_friction_cone", np.random.default_rng(seed), cfg)
        outcome = run_trial(obj, grasp, SPEC, cfg).outcome
        assert not outcome.success


def test_jaws_closing_beside_the_object_miss() -> None:
    obj = CalibrationObject("box", 0.035, 0.05)
    cfg = config()
    outcome = run_trial(obj, bad_grasp(obj, "bad_beside", np.random.default_rng(0), cfg), SPEC, cfg)
    assert not outcome.outcome.success and outcome.outcome.reason == MISSED


def test_a_load_heavier_than_the_pads_friction_slips() -> None:
    obj = CalibrationObject("box", 0.035, 0.5)
    cfg = config()
    grasp = bad_grasp(obj, "bad_heavy", np.random.default_rng(0), cfg)
    assert 2 * cfg.friction * grasp.force_n < 0.5 * 0.5 * 9.81
    outcome = run_trial(obj, grasp, SPEC, cfg).outcome
    assert not outcome.success
    assert outcome.reason in (SLIPPED, NOT_LIFTED)  # held after closing, not after the lift
    assert outcome.grasped_body is not None


def test_a_side_grasp_of_a_small_sphere_on_the_ground_is_refused() -> None:
    obj = CalibrationObject("sphere", 0.02, 0.05)
    with pytest.raises(SimConfigError, match="top grasps"):
        good_grasp(obj, "side", np.random.default_rng(0), config())


@pytest.mark.parametrize(
    "field, value",
    [("substeps", 0), ("squeeze_ramp_steps", 0), ("pad_contact_stiffness_n_m", -1.0)],
)
def test_bad_gripper_settings_are_named(field, value) -> None:
    with pytest.raises(SimConfigError, match=field):
        SimGripperConfig(**{field: value})
