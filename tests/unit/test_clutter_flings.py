"""scripts/clutter_flings.py: a replayed round's lost objects are each put in one phase."""

from __future__ import annotations

import graspnet2.sim.clutter_world as clutter_world
import graspnet2.sim.gripper as gripper_module
from tests.apps import load_script


def test_every_lost_object_is_attributed_and_the_gripper_is_restored() -> None:
    script = load_script("clutter_flings")
    names = ("_step", "_close", "_move_linear", "_close_lift_and_hold")
    methods = {n: getattr(gripper_module.SimGripper, n) for n in names}
    execute = clutter_world.ClutterWorld.execute_grasp
    # a cheap planner over two rounds of the README's novel set: every object lost during an
    # attempt is counted once, in the first phase it was fast in or as "slow"
    result = script.replay("novel", 0, [0, 1], ["grasp_planner=highest_point"])
    assert result["attempts"] >= 2 and 0 <= result["successes"] <= result["attempts"]
    assert sum(result["lost_by_first_fast_phase"].values()) == result["lost"]
    assert set(result["lost_by_first_fast_phase"]) <= {"approach", "close", "lift", "hold", "slow"}
    lost_fast = result["lost"] - result["lost_by_first_fast_phase"].get("slow", 0)
    assert lost_fast <= result["fast"]  # a lost object that was fast is a fast object too
    # highest-point grasps on rounds 0-1 lose objects, some of them fast (the watch sampled)
    assert result["lost"] > 0 and result["fast"] > 0
    # the wrappers are gone after the replay
    assert all(getattr(gripper_module.SimGripper, n) is m for n, m in methods.items())
    assert clutter_world.ClutterWorld.execute_grasp is execute


def test_a_speed_watch_keeps_each_phases_peak() -> None:
    script = load_script("clutter_flings")

    class Client:
        def __init__(self, speeds):
            self.speeds = speeds

        def getNumBodies(self):  # noqa: N802 (pybullet's names)
            return len(self.speeds)

        def getBodyUniqueId(self, k):  # noqa: N802
            return k

        def getBaseVelocity(self, body):  # noqa: N802
            return (self.speeds[body], (0.0, 0.0, 0.0))

    watch = script.SpeedWatch(0.5)
    watch.sample(Client([(0.0, 0.0, 0.0), (0.3, 0.0, -5.0)]), gripper_body=0)
    watch.phase = "lift"
    watch.sample(Client([(9.0, 0.0, 0.0), (0.6, 0.8, 0.0)]), gripper_body=0)
    assert watch.fast_phases(1) == ["lift"]  # the fall (z) is not horizontal speed
    assert watch.fast_phases(0) == []  # the gripper is not watched
    watch.start()
    assert watch.peaks == {} and watch.phase == "approach"
