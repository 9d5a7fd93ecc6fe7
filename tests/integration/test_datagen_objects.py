"""The datagen Hydra app end to end: stage=objects plans, resumes, rejects bad meshes, shards.

Planning is the cost (seconds per object), so the mesh folder is planned once per module
(``planned``) and the resume tests start from copies of that output.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hydra import compose, initialize_config_dir

from graspnet2.labelling import GraspDatabase
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.datagen import run
from graspnet2.pipelines.paths import CONFIG_DIR

#: the refusal names the top-level key, then the leaf key and both values
OTHER_NUM_POINTS = r"other settings \(changed: \['labelling'\]; labelling.num_points: 40 -> 30\)"
FAST = ["labelling.num_points=40", "labelling.num_rotations=8", "rrd_objects=2", "num_workers=1"]


def _cfg(tmp_path: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(
            config_name="datagen",
            overrides=[f"paths.output_dir={tmp_path}", *FAST, *overrides],
        )


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory) -> Path:
    """Read by every test (its path is part of the recorded settings): never written to."""
    root = tmp_path_factory.mktemp("meshes_root")
    (root / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.03, 0.05, 0.08)).export(root / "meshes" / "box.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.09).export(root / "meshes" / "can.obj")
    trimesh.creation.box(extents=(40.0, 50.0, 80.0)).export(root / "meshes" / "millimetres.obj")
    return root


@pytest.fixture(scope="module")
def planned(tmp_path_factory, mesh_folder: Path) -> tuple[Path, dict[str, float]]:
    """The mesh folder planned once with FAST (its paths.output_dir) and the run's metrics."""
    out = tmp_path_factory.mktemp("planned")
    return out, run(_cfg(out, "objects=mesh_folder", f"objects.root={mesh_folder}"))


def _copy_planned(planned: tuple[Path, dict[str, float]], output_dir: Path) -> Path:
    """``output_dir`` holding a copy of the planned run (file times kept), to resume into."""
    shutil.copytree(planned[0] / "quickstart", output_dir / "quickstart")
    return output_dir


def test_plans_rejects_and_resumes(planned, tmp_path: Path, mesh_folder: Path) -> None:
    cfg = _cfg(tmp_path, "objects=mesh_folder", f"objects.root={mesh_folder}")
    metrics = planned[1]
    _copy_planned(planned, tmp_path)
    assert metrics["planned"] == 2 and metrics["rejected"] == 1
    out = tmp_path / "quickstart" / "objects"
    report = json.loads((out / "_report_shard0of1.json").read_text())
    reasons = {o["name"]: o.get("reason", "") for o in report["objects"]}
    assert "millimetres" in reasons["millimetres"]
    db = GraspDatabase.load(out / "can.grasps.npz")
    assert db.num_major > 0 and db.meta["labelling"]["num_points"] == 40
    assert (tmp_path / "quickstart" / "object_grasps.rrd").stat().st_size > 1000
    mtime = (out / "box.grasps.npz").stat().st_mtime_ns
    again = run(cfg)  # resume: nothing to do for the two finished objects
    assert again["skipped_already_done"] == 2 and again["planned"] == 0
    assert (out / "box.grasps.npz").stat().st_mtime_ns == mtime
    # the resumed run's report still describes every object of the shard
    resumed = json.loads((out / "_report_shard0of1.json").read_text())
    assert sorted(o["name"] for o in resumed["objects"]) == sorted(reasons)
    assert resumed["summary"]["median_majors_per_object"] > 0
    assert resumed["summary"]["fraction_with_major"] == 1.0


def test_databases_from_before_the_labelling_rename_resume(
    planned, tmp_path: Path, mesh_folder: Path
) -> None:
    """Folders written when the label settings were the ``planner`` group (that key in
    _settings.json and in each database's meta) resume: nothing is refused or re-planned."""
    cfg = _cfg(tmp_path, "objects=mesh_folder", f"objects.root={mesh_folder}", "rrd_objects=0")
    _copy_planned(planned, tmp_path)
    out = tmp_path / "quickstart" / "objects"
    settings = json.loads((out / "_settings.json").read_text())
    settings["planner"] = settings.pop("labelling")
    (out / "_settings.json").write_text(json.dumps(settings))
    for path in out.glob("*.grasps.npz"):
        db = GraspDatabase.load(path)
        old_meta = {k: v for k, v in db.meta.items() if k != "labelling"}
        old_meta["planner"] = db.meta["labelling"]
        dataclasses.replace(db, meta=old_meta).save(path)
        with np.load(path) as data:  # the file holds the old key, as an old one does
            assert "planner" in json.loads(str(data["meta"]))
    mtime = (out / "box.grasps.npz").stat().st_mtime_ns
    again = run(cfg)
    assert again["skipped_already_done"] == 2 and again["planned"] == 0
    assert (out / "box.grasps.npz").stat().st_mtime_ns == mtime
    # read under the new name: the label transfer and the analytic check look it up there
    assert GraspDatabase.load(out / "box.grasps.npz").meta["labelling"]["num_points"] == 40
    assert json.loads((out / "_settings.json").read_text())["labelling"] == settings["planner"]
    # and other settings are still refused against the old record
    with pytest.raises(ConfigError, match=OTHER_NUM_POINTS):
        run(_cfg(tmp_path, "objects=mesh_folder", f"objects.root={mesh_folder}",
                 "labelling.num_points=30"))  # fmt: skip


def test_interrupted_write_is_replanned(planned, tmp_path: Path, mesh_folder: Path) -> None:
    cfg = _cfg(tmp_path, "objects=mesh_folder", f"objects.root={mesh_folder}")
    _copy_planned(planned, tmp_path)
    out = tmp_path / "quickstart" / "objects"
    (out / "box.grasps.npz").write_bytes(b"truncated")
    metrics = run(cfg)
    assert metrics["planned"] == 1 and metrics["skipped_already_done"] == 1
    GraspDatabase.load(out / "box.grasps.npz")


def test_resume_with_other_settings_is_refused_and_overwrite_replaces(
    planned, tmp_path: Path, mesh_folder: Path
) -> None:
    base = ["objects=mesh_folder", f"objects.root={mesh_folder}", "rrd_objects=0"]
    _copy_planned(planned, tmp_path)
    out = tmp_path / "quickstart" / "objects"
    # other labelling settings would leave databases of both settings side by side
    with pytest.raises(ConfigError, match=OTHER_NUM_POINTS):
        run(_cfg(tmp_path, *base, "labelling.num_points=30"))
    # a larger or smaller selection is not another setting
    assert run(_cfg(tmp_path, *base, "objects.limit=1"))["skipped_already_done"] == 1
    # overwrite with other settings and fewer objects: nothing of the old run stays
    metrics = run(
        _cfg(tmp_path, *base, "labelling.num_points=30", "objects.limit=1", "overwrite=true")
    )
    assert metrics["planned"] == 1
    remaining = sorted(p.name for p in out.glob("*.grasps.npz"))
    assert remaining == ["box.grasps.npz"]
    assert GraspDatabase.load(out / "box.grasps.npz").meta["labelling"]["num_points"] == 30


def test_shards_partition_the_objects_and_are_deterministic(
    planned, tmp_path: Path, mesh_folder: Path
) -> None:
    """Two shard jobs plan what the one unsharded run (``planned``) planned, bit for bit."""
    base = ["objects=mesh_folder", f"objects.root={mesh_folder}", "shard.count=2"]
    run(_cfg(tmp_path / "a", *base, "shard.index=0"))
    run(_cfg(tmp_path / "a", *base, "shard.index=1"))
    whole = planned[0] / "quickstart" / "objects"
    a = sorted(p.name for p in (tmp_path / "a" / "quickstart" / "objects").glob("*.npz"))
    b = sorted(p.name for p in whole.glob("*.npz"))
    assert a == b == ["box.grasps.npz", "can.grasps.npz"]
    for name in a:
        da = GraspDatabase.load(tmp_path / "a" / "quickstart" / "objects" / name)
        db = GraspDatabase.load(whole / name)
        assert np.array_equal(da.major_points, db.major_points)


def test_random_urdfs_default_and_bad_keys(tmp_path: Path) -> None:
    metrics = run(_cfg(tmp_path, "objects.limit=2"))
    assert metrics["planned"] == 2
    with pytest.raises(ConfigError, match="unknown key"):
        run(_cfg(tmp_path, "+labelling.num_point=3"))
    with pytest.raises(ConfigError, match="shard.index"):
        run(_cfg(tmp_path, "shard.index=3"))


@pytest.mark.slow  # joblib launcher: two generate.py processes
def test_cli_multirun_with_joblib_launcher(
    tmp_path: Path, mesh_folder: Path, repo_root: Path
) -> None:
    """`-m hydra/launcher=joblib_local` runs two shards as two processes."""
    cmd = [
        sys.executable,
        str(repo_root / "datagen" / "generate.py"),
        "-m",
        "hydra/launcher=joblib_local",
        "hydra.launcher.n_jobs=2",
        f"paths.output_dir={tmp_path}",
        "objects=mesh_folder",
        f"objects.root={mesh_folder}",
        "shard.count=2",
        "shard.index=0,1",
        *FAST,
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=300)
    names = sorted(p.name for p in (tmp_path / "quickstart" / "objects").glob("*.npz"))
    assert names == ["box.grasps.npz", "can.grasps.npz"]
    assert len(list((tmp_path / "quickstart" / "objects").glob("_report_shard*of2.json"))) == 2


@pytest.mark.parametrize("launcher", ["joblib_local", "slurm"])
def test_launcher_configs_compose(launcher: str) -> None:
    """The shipped launcher configs resolve (submitit's SLURM launcher without submitting)."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            config_name="datagen",
            overrides=[f"hydra/launcher={launcher}"],
            return_hydra_config=True,
        )
    target = cfg.hydra.launcher._target_
    assert ("Joblib" in target) if launcher == "joblib_local" else ("Slurm" in target)


def test_an_empty_object_selection_is_an_error_not_a_nan_report(tmp_path, mesh_folder) -> None:
    args = ("objects=mesh_folder", f"objects.root={mesh_folder}", "objects.limit=0")
    with pytest.raises(ConfigError, match="holds no objects: nothing to plan"):
        run(_cfg(tmp_path, *args))
    empty = tmp_path / "empty"
    (empty / "meshes").mkdir(parents=True)
    with pytest.raises(Exception, match="holds no mesh files"):
        run(_cfg(tmp_path, "objects=mesh_folder", f"objects.root={empty}"))


def test_a_second_datagen_on_the_same_run_is_refused(tmp_path, mesh_folder) -> None:
    from graspnet2.pipelines.locks import RunLockedError, run_lock

    cfg = _cfg(tmp_path, "objects=mesh_folder", f"objects.root={mesh_folder}")
    with (
        run_lock(cfg.objects_dir, "planning objects"),  # as if another process held it
        pytest.raises(RunLockedError, match="is planning objects in"),
    ):
        run(cfg)
    assert not list(Path(cfg.objects_dir).glob("*.grasps.npz"))  # it did none of the work
