"""Tests for graspnet2.sim.gripper: the floating gripper's frame, grasps that hold and that fail."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.geometry import GripperSpec
from graspnet2.objects import ObjectMesh
from graspnet2.sim import DropConfig, SimConfigError
from graspnet2.sim.gripper import (
    COLLISION_AT_PREGRASP,
    COLLISION_DURING_APPROACH,
    NOTHING_HELD,
    SUCCESS,
    SimGripper,
    SimGripperConfig,
)
from graspnet2.sim.tote_physics import _TotePhysics

BOX_M = 0.04


def _top_down(x: float, y: float, z: float) -> np.ndarray:
    """Grasp frame at (x, y, z) approaching straight down (z = -world z), opening along world x."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (x, y, z)
    return T


def _world(extents=(BOX_M, BOX_M, BOX_M), config: SimGripperConfig | None = None):
    """A ground plane with one box resting at the origin, no walls, and a gripper."""
    sim = _TotePhysics(DropConfig())
    box = ObjectMesh("box", trimesh.creation.box(extents=extents))
    T = np.eye(4)
    T[2, 3] = 0.5 * extents[2]
    sim.add(box, T)
    sim.remove_walls()
    sim.settle(240)
    return sim, SimGripper(sim.client, GripperSpec(), config)


@pytest.fixture()
def world():
    sim, gripper = _world()
    yield sim, gripper
    sim.close()


def test_config_validation():
    with pytest.raises(SimConfigError, match="finger_force_n"):
        SimGripperConfig(finger_force_n=-1.0)
    with pytest.raises(SimConfigError, match="min_lift_fraction"):
        SimGripperConfig(min_lift_fraction=0.0)
    with pytest.raises(SimConfigError, match="close_max_steps"):
        SimGripperConfig(close_max_steps=2.5)
    assert SimGripperConfig(finger_force_n=25).finger_force_n == 25.0


def test_force_limit_defaults_to_the_spec(world):
    _, gripper = world
    assert gripper.force_n == GripperSpec().max_grip_force_n
    sim, other = _world(config=SimGripperConfig(finger_force_n=20.0))
    assert other.force_n == 20.0
    sim.close()


def test_closing_may_always_cover_the_full_travel(world):
    _, gripper = world  # default speed: the 300-step cap already covers the paper's 30 mm
    assert gripper.close_step_limit() == gripper.config.close_max_steps
    sim, slow = _world(config=SimGripperConfig(finger_speed_m_s=0.01))
    cfg = slow.config
    assert slow.close_step_limit() * cfg.finger_speed_m_s * cfg.timestep_s >= slow.travel_m
    sim.close()


def test_base_frame_is_the_grasp_frame(world):
    """reset(T) puts the grasp frame (fingertip midpoint) at T, whatever pybullet's CoM frame."""
    sim, gripper = world
    T = _top_down(0.3, -0.2, 0.4)
    gripper.reset(T)
    np.testing.assert_allclose(gripper.T_world_grasp(), T, atol=1e-9)
    assert gripper.finger_gap_m() == pytest.approx(GripperSpec().max_opening_m)
    # the fingertips are at z = 0 of the grasp frame: world z = 0.4, the palm above them
    aabb_lo, aabb_hi = sim.client.getAABB(gripper.body, gripper.fingers[0])
    assert aabb_lo[2] == pytest.approx(0.4, abs=2e-3)


def test_top_down_grasp_of_a_box_lifts_it(world):
    sim, gripper = world
    box_body = sim.bodies[0]
    z0 = sim.T_world_obj(0)[2, 3]
    outcome = gripper.execute_grasp(_top_down(0.0, 0.0, 0.5 * BOX_M), object_bodies=[box_body])
    assert outcome.success, outcome
    assert outcome.reason == SUCCESS
    assert outcome.held_body == box_body
    assert outcome.approach_fraction == 1.0
    assert sim.T_world_obj(0)[2, 3] - z0 > 0.08  # lifted 10 cm, held
    # held between the fingers, centred: the gap is the box width (solver penetration < 2 mm)
    assert BOX_M - 0.002 < outcome.finger_gap_m < BOX_M + 0.001
    assert np.linalg.norm(sim.T_world_obj(0)[:2, 3]) < 0.003


def test_grasp_in_empty_air_holds_nothing(world):
    sim, gripper = world
    outcome = gripper.execute_grasp(_top_down(0.4, 0.0, 0.05))
    assert not outcome.success
    assert outcome.reason == NOTHING_HELD
    assert outcome.held_body is None
    assert outcome.finger_gap_m < 1e-3  # closed on nothing


def test_pregrasp_inside_an_object_fails(world):
    sim, gripper = world
    # approach along world +x, opening along y; at the pre-grasp (7 cm back along the
    # approach) the palm (4.5 to 6.5 cm behind the fingertips) cuts through the box
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    T[:3, 3] = (0.12, 0.0, 0.5 * BOX_M)
    outcome = gripper.execute_grasp(T)
    assert not outcome.success
    assert outcome.reason == COLLISION_AT_PREGRASP
    assert sim.bodies[0] in outcome.pregrasp_contacts
    assert outcome.steps == 0


def test_approach_contact_stops_and_can_abort():
    """A box wider than the opening: the fingertips land on its top face."""
    sim, gripper = _world(
        extents=(0.08, 0.08, BOX_M), config=SimGripperConfig(abort_on_approach_contact=True)
    )
    try:
        outcome = gripper.execute_grasp(_top_down(0.0, 0.0, 0.5 * BOX_M))
        assert outcome.reason == COLLISION_DURING_APPROACH
        assert sim.bodies[0] in outcome.approach_contacts
        assert 0.0 < outcome.approach_fraction < 1.0
        # stopped at the top face: fingertips about at the box top
        assert gripper.T_world_grasp()[2, 3] == pytest.approx(BOX_M, abs=4e-3)
    finally:
        sim.close()


def test_approach_contact_without_abort_closes_there(world):
    sim, gripper = world
    sim_wide, wide = _world(extents=(0.08, 0.08, BOX_M))
    try:
        outcome = wide.execute_grasp(_top_down(0.0, 0.0, 0.5 * BOX_M))
        assert outcome.reason == NOTHING_HELD  # closed above the box top
        assert outcome.approach_contacts == (sim_wide.bodies[0],)
    finally:
        sim_wide.close()


def test_cached_palm_quaternion_is_scipy_s_exactly() -> None:
    """The palm's quaternion is cached per rotation matrix: the same values as converting it
    at every step, bit for bit, and a caller cannot corrupt the cache."""
    from scipy.spatial.transform import Rotation

    from graspnet2.sim.gripper_parts import position_quat

    rng = np.random.default_rng(0)
    for R in Rotation.random(5, random_state=1).as_matrix():
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        for _ in range(3):  # first call converts, the others read the cache
            position, quat = position_quat(T)
            assert quat == Rotation.from_matrix(R).as_quat().tolist()
            assert position == T[:3, 3].tolist()
            quat[0] = 99.0
        T[:3, 3] += 0.01  # a motion: same orientation, new position
        assert position_quat(T)[0] == T[:3, 3].tolist()
