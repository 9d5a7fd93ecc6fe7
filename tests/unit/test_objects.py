"""Tests for graspnet2.objects: mesh validation and repair, random_urdfs and mesh-folder sets."""

from __future__ import annotations

import logging
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.exceptions import Graspnet2Error
from graspnet2.objects import (
    InvalidMeshError,
    MeshFolderConfig,
    MeshFolderObjectSet,
    ObjectMesh,
    ObjectSet,
    ObjectSetError,
    RandomUrdfsConfig,
    RandomUrdfsObjectSet,
    fraction_wider_than_opening,
    load_valid_objects,
    object_set_from_record,
    prepare_mesh,
    repair_mesh,
    validate_mesh,
    wider_than_opening,
)
from tests.import_probe import packages_loaded_by, probe_group

REPO_ROOT = Path(__file__).resolve().parents[2]
YCB_ROOT = (REPO_ROOT / ".." / "shared" / "ycb").resolve()


def _box(extents, center=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents).apply_translation(center)


@pytest.fixture(scope="module")
def random_urdfs() -> RandomUrdfsObjectSet:
    return RandomUrdfsObjectSet(RandomUrdfsConfig())


@pytest.fixture(scope="module")
def object_000(random_urdfs) -> ObjectMesh:
    return random_urdfs.load("000")


# ---------------------------------------------------------------------------------------------
# validation and repair


def test_valid_box_passes_and_has_expected_properties():
    obj = ObjectMesh(name="box", mesh=_box((0.04, 0.06, 0.10), center=(0.01, 0, 0)))
    np.testing.assert_allclose(obj.volume_m3, 0.04 * 0.06 * 0.10)
    np.testing.assert_allclose(obj.center_of_mass, [0.01, 0, 0], atol=1e-12)
    np.testing.assert_allclose(obj.extents_m, [0.04, 0.06, 0.10])
    np.testing.assert_allclose(obj.obb_extents_m, [0.04, 0.06, 0.10], atol=1e-9)
    np.testing.assert_allclose(obj.min_width_m, 0.04, atol=1e-9)
    half_diagonal = 0.5 * np.linalg.norm([0.04, 0.06, 0.10])
    np.testing.assert_allclose(obj.max_vertex_distance_from_com_m, half_diagonal)
    np.testing.assert_allclose(obj.torque_scale, 1.0 / half_diagonal)
    np.testing.assert_allclose(obj.mass_kg(), obj.volume_m3 * 500.0)  # 0.5 g/cm^3
    np.testing.assert_allclose(obj.mass_kg(1000.0), 2 * obj.mass_kg())
    # Box inertia about its centre: m/12 (b^2 + c^2) on the diagonal.
    m = obj.mass_kg()
    expected = m / 12 * np.array([0.06**2 + 0.10**2, 0.04**2 + 0.10**2, 0.04**2 + 0.06**2])
    np.testing.assert_allclose(np.diag(obj.inertia_kg_m2()), expected, rtol=1e-9)
    assert obj.body_count == 1


def test_millimetre_mesh_is_rejected_with_units_hint():
    with pytest.raises(InvalidMeshError, match="looks like millimetres read as metres") as info:
        prepare_mesh(_box((40.0, 20.0, 10.0)), "mm_box")
    assert "longest side 40 m" in str(info.value)
    assert "rescale by 0.001" in info.value.reason
    assert info.value.name == "mm_box" and "mm_box" in str(info.value)


def test_rescaled_millimetre_mesh_is_valid():
    prepare_mesh(_box((40.0, 20.0, 10.0)).apply_scale(0.001), "mm_box")


def test_tiny_mesh_is_rejected():
    with pytest.raises(InvalidMeshError, match="below 5 mm"):
        prepare_mesh(_box((0.001, 0.001, 0.001)), "tiny")


def test_open_mesh_is_rejected():
    box = _box((0.05, 0.05, 0.05))
    box.update_faces(np.arange(1, len(box.faces)))
    with pytest.raises(InvalidMeshError, match="not watertight.*boundary edges"):
        prepare_mesh(box, "open_box")


def test_empty_mesh_is_rejected():
    with pytest.raises(InvalidMeshError, match="empty mesh"):
        prepare_mesh(trimesh.Trimesh(), "empty")


def test_nan_vertices_are_rejected():
    box = _box((0.05, 0.05, 0.05))
    vertices = box.vertices.copy()
    vertices[3] = np.nan
    bad = trimesh.Trimesh(vertices, box.faces, process=False)
    with pytest.raises(InvalidMeshError, match="1 of 8 vertices are NaN"):
        prepare_mesh(bad, "nan_box")


def test_inverted_mesh_is_rejected_by_validation_and_fixed_by_repair():
    box = _box((0.05, 0.05, 0.05))
    box.invert()
    assert box.volume < 0
    with pytest.raises(InvalidMeshError, match="inverted winding"):
        validate_mesh(box, "inside_out")
    fixed = repair_mesh(box)
    validate_mesh(fixed, "inside_out")
    np.testing.assert_allclose(fixed.volume, 0.05**3)
    assert box.volume < 0  # repair works on a copy


def test_uv_seams_are_merged_by_repair():
    # An OBJ export with per-face vertices (as seams produce) is not watertight until merged.
    box = _box((0.05, 0.05, 0.05))
    split = trimesh.Trimesh(
        box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False
    )
    assert not split.is_watertight
    validate_mesh(repair_mesh(split), "seams")


def test_object_mesh_construction_validates():
    with pytest.raises(InvalidMeshError, match="millimetres"):
        ObjectMesh(name="big", mesh=_box((121.0, 50.0, 30.0)))


def test_invalid_mesh_error_is_a_project_value_error_and_pickles():
    err = InvalidMeshError("x", "because")
    assert isinstance(err, ValueError) and isinstance(err, Graspnet2Error)
    back = pickle.loads(pickle.dumps(err))
    assert (back.name, back.reason, str(back)) == ("x", "because", str(err))


def test_wider_than_opening():
    objects = [
        ObjectMesh(name=f"b{i}", mesh=_box(e))
        for i, e in enumerate([(0.07, 0.08, 0.09), (0.03, 0.10, 0.10), (0.061, 0.2, 0.2)])
    ]
    assert [wider_than_opening(o, 0.060) for o in objects] == [True, False, True]
    assert fraction_wider_than_opening(objects, 0.060) == pytest.approx(2 / 3)
    assert fraction_wider_than_opening(objects, 0.065, measure="min_width") == pytest.approx(1 / 3)
    assert np.isnan(fraction_wider_than_opening([], 0.06))
    with pytest.raises(ValueError, match="unknown measure"):
        wider_than_opening(objects[0], 0.06, measure="aabb")


# ---------------------------------------------------------------------------------------------
# random_urdfs


def test_random_urdf_object_loads(object_000):
    obj = object_000
    assert obj.name == "000" and obj.source.name == "000.urdf"
    assert obj.mesh.is_watertight and obj.mesh.is_winding_consistent and obj.volume_m3 > 0
    assert obj.body_count == 1
    assert 0.02 < obj.extents_m.max() < 0.3  # URDF scale 0.015 applied: tens of mm
    assert len(obj.collision_pieces) > 1
    assert all(p.is_convex and p.is_volume for p in obj.collision_pieces)
    assert np.all(np.diff(obj.obb_extents_m) >= 0)
    assert obj.min_width_m <= obj.obb_extents_m[0] + 1e-12
    # The weld grows the surface by 0.01 mm here: the volume stays within 2 % of the pieces'.
    pieces_volume = sum(p.volume for p in obj.collision_pieces)
    assert obj.volume_m3 == pytest.approx(pieces_volume, rel=0.02)


def test_union_leaves_no_faces_inside_the_solid(object_000):
    """A sample on a face inside the solid has solid just outside it (along its normal)."""
    obj = object_000
    eps = 1e-4  # larger than the micrometre gaps between pieces

    def fraction_inside(mesh: trimesh.Trimesh) -> float:
        points, faces = trimesh.sample.sample_surface(mesh, 2000, seed=0)
        return float(obj.mesh.contains(points + eps * mesh.face_normals[faces]).mean())

    raw = trimesh.util.concatenate(list(obj.collision_pieces))
    assert fraction_inside(raw) > 0.05  # the pieces' touching faces (about 19 % for object 000)
    # On the union only samples within eps of a concave crease step into the solid (~0.03 %).
    assert fraction_inside(obj.mesh) < 0.002


def test_object_168_nan_vertices_rejected_and_run_continues(random_urdfs, caplog):
    with pytest.raises(InvalidMeshError, match="NaN") as info:
        random_urdfs.load("168")
    assert info.value.name == "168"
    subset = RandomUrdfsObjectSet(RandomUrdfsConfig(ids=(167, 168, 169)))
    with caplog.at_level(logging.INFO, logger="graspnet2.objects"):
        valid, rejects = load_valid_objects(subset)
    assert [o.name for o in valid] == ["167", "169"]
    assert [name for name, _ in rejects] == ["168"] and "NaN" in rejects[0][1]
    assert any("168" in r.message and r.levelno == logging.WARNING for r in caplog.records)
    assert any("loaded 2 of 3 objects (1 rejected)" in r.message for r in caplog.records)


def test_random_urdfs_names_are_deterministic_windows(random_urdfs):
    names = random_urdfs.names()
    assert len(names) == 1000 and names[:2] == ["000", "001"] and names[-1] == "999"
    window = RandomUrdfsObjectSet(RandomUrdfsConfig(start=10, limit=3))
    assert window.names() == ["010", "011", "012"]
    chosen = RandomUrdfsObjectSet(RandomUrdfsConfig(ids=[5, 2, 900], limit=2))
    assert chosen.config.ids == (5, 2, 900)  # a (Hydra) list becomes a tuple
    assert chosen.names() == ["005", "002"]


def test_random_urdfs_bad_configs(tmp_path):
    with pytest.raises(ObjectSetError, match="limit"):
        RandomUrdfsConfig(limit=-1)
    with pytest.raises(ObjectSetError, match="ids"):
        RandomUrdfsConfig(ids=(-3,))
    with pytest.raises(FileNotFoundError, match="1000, 1001"):
        RandomUrdfsObjectSet(RandomUrdfsConfig(ids=(1, 1000, 1001))).names()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        RandomUrdfsObjectSet(RandomUrdfsConfig(data_root=str(tmp_path / "nowhere"))).names()


URDF = """<robot name="blob"><link name="l">
  <visual><origin rpy="0 0 1.5707963267948966" xyz="0.1 0 0"/>
    <geometry><mesh filename="{name}.obj" scale="0.01 0.01 0.01"/></geometry></visual>
  <collision><origin rpy="0 0 1.5707963267948966" xyz="0.1 0 0"/>
    <geometry><mesh filename="{name}.obj" scale="0.01 0.01 0.01"/></geometry></collision>
</link></robot>"""


def test_urdf_scale_and_origin_are_applied(tmp_path):
    # Two touching 2 x 3 x 4 cm halves (in centimetres, scale 0.01), turned 90 deg about z.
    halves = [_box((1.0, 3.0, 4.0), (-0.5, 0, 0)), _box((1.0, 3.0, 4.0), (0.5, 0, 0))]
    _write_obj_groups(tmp_path / "007" / "007.obj", halves)
    (tmp_path / "007" / "007.urdf").write_text(URDF.format(name="007"))
    (tmp_path / "008").mkdir()
    (tmp_path / "008" / "008.urdf").write_text(
        '<robot name="b"><link name="l"><visual><geometry><box size="1 1 1"/></geometry>'
        "</visual></link></robot>"
    )
    folder = RandomUrdfsObjectSet(RandomUrdfsConfig(data_root=str(tmp_path)))
    assert folder.names() == ["007", "008"]
    obj = folder.load("007")
    np.testing.assert_allclose(obj.extents_m, [0.03, 0.02, 0.04], atol=1e-4)  # +- the weld
    np.testing.assert_allclose(obj.center_of_mass, [0.1, 0, 0], atol=1e-9)
    assert obj.body_count == 1 and len(obj.collision_pieces) == 2
    with pytest.raises(InvalidMeshError, match="not a mesh"):
        folder.load("008")


def test_object_set_pickles_for_worker_processes():
    subset = RandomUrdfsObjectSet(RandomUrdfsConfig(ids=(3,)))
    subset.names()
    clone = pickle.loads(pickle.dumps(subset))
    assert clone.names() == ["003"]
    obj = pickle.loads(pickle.dumps(clone.load("003")))
    assert obj.mesh.is_watertight and obj.name == "003"


@probe_group
def test_objects_package_never_imports_pybullet():
    code = "import graspnet2.objects as o; o.RandomUrdfsObjectSet().names()"
    assert "pybullet" not in packages_loaded_by("graspnet2.objects", {"pybullet"}, code)


# ---------------------------------------------------------------------------------------------
# factory


def test_object_sets_from_their_settings_and_from_records():
    made = RandomUrdfsConfig(limit=2, ids=(7, 8, 9)).object_set()
    assert isinstance(made, RandomUrdfsObjectSet) and isinstance(made, ObjectSet)
    assert made.names() == ["007", "008"]
    folder = MeshFolderConfig(root="/some/where", scale=0.001).object_set()
    assert isinstance(folder, MeshFolderObjectSet) and folder.config.scale == 0.001
    # what a dataset recorded: the settings class and its fields; before _target_, the kind
    record = {"_target_": "graspnet2.objects.RandomUrdfsConfig", "limit": 2, "ids": [7, 8, 9]}
    assert object_set_from_record(record).names() == ["007", "008"]
    assert object_set_from_record({"kind": "random_urdfs", "ids": [7]}).names() == ["007"]
    with pytest.raises(ObjectSetError, match="not an object-set settings class"):
        object_set_from_record({"_target_": "os.system"})
    with pytest.raises(ObjectSetError, match="not an object-set settings class"):
        object_set_from_record({"kind": "ycb_online"})
    with pytest.raises(ObjectSetError, match="no field.*'limt'.*accepted: limit"):
        object_set_from_record({"_target_": "graspnet2.objects.RandomUrdfsConfig", "limt": 3})
    with pytest.raises(ObjectSetError, match="root"):
        object_set_from_record({"_target_": "graspnet2.objects.MeshFolderConfig"})


# ---------------------------------------------------------------------------------------------
# mesh folders


def _write_obj_groups(path: Path, pieces: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(trimesh.exchange.obj.export_obj(trimesh.Scene(pieces)))


def test_mesh_folder_good_and_bad(tmp_path):
    good = _box((0.05, 0.06, 0.07))
    halves = [_box((0.05, 0.03, 0.07), (0, -0.015, 0)), _box((0.05, 0.03, 0.07), (0, 0.015, 0))]
    (tmp_path / "meshes").mkdir()
    good.export(tmp_path / "meshes" / "good.obj")
    _box((40.0, 30.0, 20.0)).export(tmp_path / "meshes" / "bad.obj")  # millimetres
    (tmp_path / "meshes" / "notes.txt").write_text("not a mesh")
    _write_obj_groups(tmp_path / "collision" / "good.obj", halves)

    folder = MeshFolderObjectSet(MeshFolderConfig(root=str(tmp_path)))
    assert folder.names() == ["bad", "good"]
    valid, rejects = load_valid_objects(folder)
    assert [o.name for o in valid] == ["good"]
    assert len(valid[0].collision_pieces) == 2
    np.testing.assert_allclose(valid[0].volume_m3, 0.05 * 0.06 * 0.07)
    assert [n for n, _ in rejects] == ["bad"] and "millimetres" in rejects[0][1]

    rescaled = MeshFolderObjectSet(MeshFolderConfig(root=str(tmp_path), scale=0.001))
    obj = rescaled.load("bad")
    np.testing.assert_allclose(obj.extents_m, [0.04, 0.03, 0.02])
    assert obj.collision_pieces == ()


def test_mesh_folder_unites_overlapping_pieces(tmp_path):
    overlapping = [_box((0.06, 0.02, 0.02)), _box((0.02, 0.06, 0.02))]  # a plus sign
    _write_obj_groups(tmp_path / "meshes" / "plus.obj", overlapping)
    obj = MeshFolderObjectSet(MeshFolderConfig(root=str(tmp_path))).load("plus")
    assert obj.body_count == 1
    # rtol: the manifold engine computes in float32.
    np.testing.assert_allclose(obj.volume_m3, 2 * 0.06 * 0.02 * 0.02 - 0.02**3, rtol=1e-6)


def test_mesh_folder_missing_root(tmp_path):
    missing = tmp_path / "no_such_folder"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        MeshFolderObjectSet(MeshFolderConfig(root=str(missing))).names()
    with pytest.raises(FileNotFoundError, match="no meshes/ subfolder"):
        MeshFolderObjectSet(MeshFolderConfig(root=str(tmp_path))).names()


def test_ycb_folder_loads():
    if not YCB_ROOT.is_dir():
        pytest.skip(f"no YCB folder at {YCB_ROOT}")
    ycb = MeshFolderObjectSet(MeshFolderConfig(root=str(YCB_ROOT)))
    names = ycb.names()
    assert "003_cracker_box" in names and names == sorted(names)
    pieces = {"003_cracker_box": 2, "024_bowl": 104, "035_power_drill": 3}
    for name, count in pieces.items():
        obj = ycb.load(name)
        assert obj.mesh.is_watertight and obj.body_count == 1
        assert 0.1 < obj.extents_m.max() < 0.3
        assert len(obj.collision_pieces) == count
        assert all(p.is_convex for p in obj.collision_pieces)


def test_a_mesh_folder_without_meshes_or_root_says_what_to_set(tmp_path):
    from graspnet2.objects.errors import ObjectSetError

    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "notes.txt").write_text("no meshes here")
    with pytest.raises(ObjectSetError, match=r"meshes holds no mesh files \(.*\.obj"):
        MeshFolderObjectSet(MeshFolderConfig(root=str(tmp_path))).names()
    for unset in ("???", ""):
        with pytest.raises(ObjectSetError, match=r"objects\.root is not set.*objects\.root="):
            MeshFolderConfig(root=unset)
    a_file = tmp_path / "file.obj"
    a_file.write_text("")
    with pytest.raises(
        FileNotFoundError, match=r"objects\.root=.*file\.obj does not exist \(it is a file\)"
    ):
        MeshFolderObjectSet(MeshFolderConfig(root=str(a_file))).names()
