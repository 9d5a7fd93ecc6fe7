"""Rescaling objects to fit the gripper: sizes within the range, reproducible, recorded."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspnet2.objects import (
    MeshFolderConfig,
    ObjectMesh,
    ObjectSetError,
    RandomUrdfsConfig,
    SizeFitConfig,
    fit_to_gripper,
)

OPENING = 0.06
FIT = {"max_opening_m": OPENING, "min_fraction": 0.3, "max_fraction": 0.9, "seed": 0}


def _box(name: str, extents=(0.02, 0.08, 0.1)) -> ObjectMesh:
    mesh = trimesh.creation.box(extents=extents)
    pieces = (trimesh.creation.box(extents=extents),)
    return ObjectMesh(name=name, mesh=mesh, collision_pieces=pieces)


def test_fitted_boxes_have_their_smallest_width_in_the_range():
    cfg = SizeFitConfig(**FIT)
    widths = []
    for i in range(40):
        fitted = fit_to_gripper(_box(f"b{i}", (0.05 + 0.001 * i, 0.2, 0.3)), cfg)
        widths.append(fitted.min_width_m)
        # the collision pieces are scaled with the surface
        assert np.allclose(fitted.collision_pieces[0].extents, fitted.mesh.extents)
        assert fitted.scale == pytest.approx(fitted.min_width_m / (0.05 + 0.001 * i))
    widths = np.array(widths)
    assert widths.min() >= 0.3 * OPENING - 1e-9 and widths.max() <= 0.9 * OPENING + 1e-9
    assert widths.std() > 0.005  # a real spread, not one size for all


def test_draw_is_reproducible_per_name_and_seed():
    a, b = SizeFitConfig(**FIT), SizeFitConfig(**FIT)
    assert a.target_min_width_m("017") == b.target_min_width_m("017")
    assert a.target_min_width_m("017") != a.target_min_width_m("018")
    other = SizeFitConfig(**{**FIT, "seed": 1})
    assert other.target_min_width_m("017") != a.target_min_width_m("017")


def test_bad_size_fit_values_are_named():
    with pytest.raises(ObjectSetError, match="max_opening_m"):
        SizeFitConfig(max_opening_m=60.0)  # millimetres
    with pytest.raises(ObjectSetError, match="min_fraction"):
        SizeFitConfig(max_opening_m=OPENING, min_fraction=0.9, max_fraction=0.3)
    # a mapping (a Hydra node) is built by the object set's config, naming the bad key
    bad_key = r"size_fit: unknown key\(s\) \[.minfraction.\].*did you mean min_fraction"
    with pytest.raises(ObjectSetError, match=bad_key):
        RandomUrdfsConfig(size_fit={"max_opening_m": OPENING, "minfraction": 0.2})
    with pytest.raises(ObjectSetError, match=r"missing key\(s\) \['max_opening_m'\]"):
        RandomUrdfsConfig(size_fit={"min_fraction": 0.2})
    with pytest.raises(ObjectSetError, match="size_fit must be a SizeFitConfig or None, got int"):
        RandomUrdfsConfig(size_fit=3)


def test_random_urdfs_rescaled_at_load_and_recorded():
    plain = RandomUrdfsConfig(limit=3).object_set()
    fitted = RandomUrdfsConfig(limit=3, size_fit=FIT).object_set()
    for name in fitted.names():
        a, b = plain.load(name), fitted.load(name)
        target = SizeFitConfig(**FIT).target_min_width_m(name)
        assert b.min_width_m == pytest.approx(target, rel=1e-6)
        assert b.scale == pytest.approx(target / a.min_width_m, rel=1e-6)
        assert a.scale == 1.0
        # loading again gives the same size (reproducible in another process / stage)
        assert RandomUrdfsConfig(ids=(int(name),), size_fit=FIT).object_set().load(
            name
        ).min_width_m == pytest.approx(b.min_width_m)


def test_mesh_folder_keeps_real_sizes_unless_asked(tmp_path):
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.03, 0.05, 0.07)).export(tmp_path / "meshes" / "box.obj")
    assert MeshFolderConfig(root=str(tmp_path)).size_fit is None
    kept = MeshFolderConfig(root=str(tmp_path)).object_set().load("box")
    assert kept.min_width_m == pytest.approx(0.03) and kept.scale == 1.0
    fitted = MeshFolderConfig(root=str(tmp_path), size_fit=FIT).object_set().load("box")
    assert fitted.min_width_m == pytest.approx(SizeFitConfig(**FIT).target_min_width_m("box"))


def test_planned_database_records_the_scale(tmp_path):
    from graspnet2.geometry.gripper import GripperSpec
    from graspnet2.labelling.config import LabellingConfig
    from graspnet2.labelling.single_object import plan_object

    obj = fit_to_gripper(_box("b"), SizeFitConfig(**FIT))
    cfg = LabellingConfig(num_points=20, num_rotations=4)
    db = plan_object(obj, GripperSpec(), cfg, np.random.default_rng(0))
    assert db.meta["object_scale"] == pytest.approx(obj.scale)
    assert db.meta["min_width_m"] == pytest.approx(obj.min_width_m)
