"""Tests for graspnet2.sim.drop: the drop configuration, body frames and drops into the tote."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.objects import ObjectMesh, RandomUrdfsConfig, RandomUrdfsObjectSet
from graspnet2.sim import DropConfig, SimConfigError, drop_scene, principal_frame
from graspnet2.sim.tote_physics import random_rotation

TOTE_HALF = 0.1


@pytest.fixture(scope="module")
def urdf_objects() -> list[ObjectMesh]:
    object_set = RandomUrdfsObjectSet(RandomUrdfsConfig(ids=(0, 3, 4, 6)))
    return [object_set.load(name) for name in object_set.names()]


@pytest.fixture(scope="module")
def dropped(urdf_objects):
    return drop_scene(urdf_objects, DropConfig(), np.random.default_rng(11))


def _box(extents=(0.06, 0.04, 0.03), center=(0.0, 0.0, 0.0)) -> ObjectMesh:
    mesh = trimesh.creation.box(extents=extents).apply_translation(center)
    return ObjectMesh(name="box", mesh=mesh)


def _pose(t, R=None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    if R is not None:
        T[:3, :3] = R
    return T


def _placed(obj: ObjectMesh, T: np.ndarray) -> trimesh.Trimesh:
    return obj.mesh.copy().apply_transform(T)


# ---------------------------------------------------------------------------------------------
# configuration


def test_default_config_is_the_paper_setup():
    cfg = DropConfig()
    assert (cfg.min_objects, cfg.max_objects, cfg.tote_size_m, cfg.density_kg_m3) == (
        1,
        8,
        0.2,
        500.0,
    )
    counts = {cfg.sample_object_count(np.random.default_rng(s)) for s in range(200)}
    assert counts == set(range(1, 9))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"min_objects": 0}, "min_objects"),
        ({"min_objects": 5, "max_objects": 4}, "min_objects"),
        ({"wall_height_m": 0.0}, "wall_height_m"),
        ({"drop_height_range_m": (0.3, 0.1)}, "drop_height_range_m"),
        ({"drop_height_range_m": 0.1}, "drop_height_range_m"),
        ({"lateral_friction": -0.1}, "lateral_friction"),
        ({"timestep_s": 0.5}, "timestep_s"),
        ({"settle_max_steps": 1.5}, "settle_max_steps"),
        ({"density_kg_m3": float("nan")}, "density_kg_m3"),
    ],
)
def test_invalid_drop_config_raises(kwargs, match):
    with pytest.raises(SimConfigError, match=match):
        DropConfig(**kwargs)


def test_drop_config_accepts_lists_from_yaml():
    cfg = DropConfig(drop_height_range_m=[0.02, 0.1])
    assert cfg.drop_height_range_m == (0.02, 0.1)


def test_random_rotation_is_a_rotation():
    R = random_rotation(np.random.default_rng(0))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_principal_frame_diagonalises_the_inertia(urdf_objects):
    obj = urdf_objects[0]
    T_obj_body, moments = principal_frame(obj, 500.0)
    R = T_obj_body[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(T_obj_body[:3, 3], obj.center_of_mass)
    inertia_body = R.T @ obj.inertia_kg_m2(500.0) @ R
    np.testing.assert_allclose(inertia_body, np.diag(moments), atol=1e-9 * moments.max())


# ---------------------------------------------------------------------------------------------
# drops


def test_drop_scene_objects_rest_on_the_ground_inside_the_tote(urdf_objects, dropped):
    assert dropped.stats.settled
    assert dropped.stats.steps > 0 and dropped.stats.sim_seconds > 0
    assert len(dropped) + len(dropped.removed) == len(urdf_objects)
    assert len(dropped) >= 3, dropped.removed
    lowest = []
    for k, T in zip(dropped.indices, dropped.T_world_obj, strict=True):
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
        mesh = _placed(urdf_objects[k], T)
        com = mesh.center_mass
        assert abs(com[0]) <= TOTE_HALF + 0.01 and abs(com[1]) <= TOTE_HALF + 0.01
        assert mesh.bounds[0, 2] > -0.002  # at most a little penetration of the ground
        lowest.append(mesh.bounds[0, 2])
    assert min(lowest) < 0.002  # the pile stands on the ground, not in the air
    assert dropped.object_names == tuple(urdf_objects[k].name for k in dropped.indices)


def test_drop_scene_is_at_rest(urdf_objects, dropped):
    """Re-dropping from the resting poses (walls up, then removed) barely moves anything."""
    again = drop_scene(
        [urdf_objects[k] for k in dropped.indices],
        DropConfig(),
        np.random.default_rng(0),
        T_world_obj_init=dropped.T_world_obj,
    )
    assert len(again) == len(dropped)
    moved = np.linalg.norm(again.T_world_obj[:, :3, 3] - dropped.T_world_obj[:, :3, 3], axis=1)
    assert moved.max() < 0.01


def test_drop_scene_is_deterministic(urdf_objects, dropped):
    again = drop_scene(urdf_objects, DropConfig(), np.random.default_rng(11))
    np.testing.assert_array_equal(again.indices, dropped.indices)
    np.testing.assert_allclose(again.T_world_obj, dropped.T_world_obj, atol=1e-12)
    other = drop_scene(urdf_objects[:2], DropConfig(), np.random.default_rng(12))
    assert not np.allclose(other.T_world_obj[0], dropped.T_world_obj[0])


def test_resting_box_pose_is_the_object_frame():
    """A box whose frame is off its centre of mass rests flat with its face on the ground."""
    box = _box(extents=(0.06, 0.04, 0.03), center=(0.02, -0.01, 0.005))
    c, s = np.cos(0.7), np.sin(0.7)
    T0 = _pose((0.01, 0.02, 0.1), np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))
    scene = drop_scene([box], DropConfig(), np.random.default_rng(0), T_world_obj_init=T0[None])
    assert len(scene) == 1 and not scene.removed
    mesh = _placed(box, scene.T_world_obj[0])
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1.5e-3)  # within the collision margin
    assert mesh.bounds[1, 2] == pytest.approx(0.03, abs=1.5e-3)
    np.testing.assert_allclose(scene.T_world_obj[0][:3, 2], [0, 0, 1], atol=1e-2)
    np.testing.assert_allclose(mesh.center_mass[:2], (T0 @ [0.02, -0.01, 0.005, 1])[:2], atol=0.005)


def test_object_outside_the_tote_is_removed_with_a_reason():
    box = _box()
    T0 = np.stack([_pose((0.3, 0.0, 0.05)), _pose((0.0, 0.0, 0.05))])
    scene = drop_scene([box, _box()], DropConfig(), np.random.default_rng(0), T_world_obj_init=T0)
    assert scene.object_names == ("box",)
    np.testing.assert_array_equal(scene.indices, [1])
    assert len(scene.removed) == 1
    name, reason = scene.removed[0]
    assert name == "box" and "outside the tote footprint" in reason and "0.300" in reason
    assert scene.stats.escaped_with_walls == 1
    assert len(scene.placed_meshes([box, box])) == 1


def test_scene_with_nothing_left_is_flagged_empty():
    scene = drop_scene(
        [_box()],
        DropConfig(),
        np.random.default_rng(0),
        T_world_obj_init=_pose((0, -0.4, 0.05))[None],
    )
    assert scene.empty and len(scene) == 0
    assert scene.T_world_obj.shape == (0, 4, 4)
    assert "all 1 objects were removed" in scene.skip_reason


def test_drop_scene_rejects_bad_input():
    with pytest.raises(SimConfigError, match="at least one"):
        drop_scene([], DropConfig(), np.random.default_rng(0))
    with pytest.raises(SimConfigError, match="max_objects"):
        drop_scene([_box()] * 3, DropConfig(max_objects=2), np.random.default_rng(0))
    with pytest.raises(SimConfigError, match="T_world_obj_init"):
        drop_scene([_box()], DropConfig(), np.random.default_rng(0), T_world_obj_init=np.eye(4))
