"""GripperSpec: validation, box layout; fcl, trimesh and URDF models from one set of numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.exceptions import GripperSpecError
from graspnet2.geometry import GripperSpec
from graspnet2.labelling.gripper_models import (
    GripperCollisionModel,
    gripper_mesh,
    mesh_collision_object,
)

CONF = Path(__file__).resolve().parents[2] / "conf" / "gripper"


@pytest.mark.parametrize(
    "name, opening", [("paper", 0.06), ("franka_panda", 0.08), ("robotiq_2f85", 0.085)]
)
def test_yaml_specs_load(name: str, opening: float) -> None:
    spec = GripperSpec.from_yaml(CONF / f"{name}.yaml")
    assert spec.max_opening_m == pytest.approx(opening)


def test_default_is_the_paper_gripper() -> None:
    assert GripperSpec().max_opening_m == pytest.approx(0.060)
    assert GripperSpec() == GripperSpec.from_yaml(CONF / "paper.yaml")


def test_box_layout_leaves_the_opening_free() -> None:
    spec = GripperSpec()
    pos, neg, palm = spec.boxes()
    gap = pos.bounds_grasp()[0, 0] - neg.bounds_grasp()[1, 0]
    assert gap == pytest.approx(spec.max_opening_m)
    assert pos.bounds_grasp()[1, 2] == pytest.approx(0.0)  # fingertips at z = 0
    assert palm.bounds_grasp()[1, 2] == pytest.approx(-spec.finger_length_m)
    half = spec.boxes(opening_m=0.02)
    assert half[0].bounds_grasp()[0, 0] - half[1].bounds_grasp()[1, 0] == pytest.approx(0.02)


@pytest.mark.parametrize(
    "override, match",
    [
        ({"max_opening_m": 60.0}, "millimetres"),
        ({"finger_length_m": -0.01}, "> 0"),
        ({"palm_length_m": 0.01}, "shorter"),
    ],
)
def test_bad_specs_raise_clear_errors(override: dict, match: str) -> None:
    with pytest.raises(GripperSpecError, match=match):
        GripperSpec(**override)


def test_unknown_yaml_key_is_rejected() -> None:
    words = r"gripper: unknown key\(s\) \['max_openin_m'\]; valid keys: .*did you mean max_open"
    with pytest.raises(GripperSpecError, match=words):
        GripperSpec.from_plain({"max_openin_m": 0.06})


def test_trimesh_and_fcl_models_agree_with_boxes() -> None:
    spec = GripperSpec()
    mesh = gripper_mesh(spec)
    expected = sum(np.prod(b.extents_m) for b in spec.boxes())
    assert mesh.volume == pytest.approx(expected, rel=1e-6)
    model = GripperCollisionModel(spec)
    # a 20 mm cube between the open fingers, just below the palm: free; moved into a finger: hit
    cube = mesh_collision_object(trimesh.creation.box(extents=(0.02, 0.02, 0.02)))
    T = np.eye(4)
    T[2, 3] = 0.015  # fingertips 5 mm past the cube (fingers extend back along -z)
    assert not model.collides(T, cube)
    T_side = T.copy()
    T_side[0, 3] = 0.035  # shift the gripper so the negative finger overlaps the cube
    assert model.collides(T_side, cube)


def test_urdf_loads_in_pybullet(tmp_path: Path) -> None:
    pybullet = pytest.importorskip("pybullet")
    from pybullet_utils.bullet_client import BulletClient

    spec = GripperSpec.from_yaml(CONF / "franka_panda.yaml")
    urdf = tmp_path / "gripper.urdf"
    urdf.write_text(spec.to_urdf())
    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        body = client.loadURDF(str(urdf), useFixedBase=True)
        assert client.getNumJoints(body) == 2
        for j in range(2):
            info = client.getJointInfo(body, j)
            assert info[2] == pybullet.JOINT_PRISMATIC
            assert info[8] == pytest.approx(0.0) and info[9] == pytest.approx(0.04)  # limits
        lo, hi = client.getAABB(body, -1)
        assert hi[0] - lo[0] == pytest.approx(spec.palm_extent_x_m, abs=2e-3)
    finally:
        client.disconnect()
