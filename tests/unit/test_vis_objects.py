"""rerun .rrd and PNG of an object's grasp database: written, loadable, expected entities."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspnet2.geometry import GripperSpec
from graspnet2.labelling import LabellingConfig, plan_object
from graspnet2.objects import ObjectMesh
from graspnet2.vis.object_grasps_cli import main as cli_main
from graspnet2.vis.plots import plot_object_grasps
from graspnet2.vis.rerun_objects import save_object_databases_rrd


@pytest.fixture(scope="module")
def db():
    obj = ObjectMesh("box", trimesh.creation.box(extents=(0.03, 0.05, 0.08)))
    database = plan_object(
        obj,
        GripperSpec(),
        LabellingConfig(num_points=40, num_rotations=8),
        np.random.default_rng(0),
    )
    database.extra["mesh_vertices"] = obj.mesh.vertices.astype(np.float32)
    database.extra["mesh_faces"] = obj.mesh.faces.astype(np.int32)
    return database


def _rerun_binary() -> str | None:
    return shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")


def test_rrd_has_mesh_grasps_negatives_and_supplementary(tmp_path: Path, db) -> None:
    path = save_object_databases_rrd([db], tmp_path / "objects.rrd")
    assert path.stat().st_size > 1000
    binary = _rerun_binary()
    if binary is None:
        pytest.skip("rerun CLI not found")
    subprocess.run([binary, "rrd", "verify", str(path)], check=True, capture_output=True)
    listing = subprocess.run(
        [binary, "rrd", "print", str(path)], check=True, capture_output=True, text=True
    ).stdout
    for entity in (
        "/object/mesh",
        "/object/major_grasps",
        "/object/negative_points",
        "/object/supplementary",
    ):
        assert f"- {entity} -" in listing


def test_png_and_cli(tmp_path: Path, db) -> None:
    png = plot_object_grasps([db, db], tmp_path / "grasps.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    db.save(tmp_path / "dbs" / "box.grasps.npz")
    assert cli_main(["--db-dir", str(tmp_path / "dbs"), "--out", str(tmp_path / "cli.rrd")]) == 0
    assert (tmp_path / "cli.rrd").stat().st_size > 1000
    with pytest.raises(SystemExit):
        cli_main(["--db-dir", str(tmp_path / "empty"), "--out", str(tmp_path / "x.rrd")])


def test_validation_rrd_draws_predicted_grasps_at_eq4_depth(tmp_path: Path) -> None:
    import torch

    from graspnet2.data.datamodule import SceneBatch
    from graspnet2.nn import GraspNetOutput
    from graspnet2.vis.rerun_callback import RerunPredictionCallback, write_prediction_rrd

    rng = np.random.default_rng(0)
    n = 512
    pts = np.concatenate([rng.uniform(-0.3, 0.3, (n, 2)), np.zeros((n, 1))], axis=1)  # ground
    fields = dict(
        points=torch.tensor(pts[None], dtype=torch.float32),
        labels=torch.zeros(1, n, 8),
        masks=torch.zeros(1, n, 4),
        source=torch.zeros(1, n, dtype=torch.int64),
        segment=torch.zeros(1, n, dtype=torch.int64),
        centroid=torch.zeros(1, 3),
        scale=torch.ones(1),
        scene_id=["s0"],
        view_index=[0],
    )
    batch = SceneBatch(**{k: v for k, v in fields.items() if k in SceneBatch.__dataclass_fields__})
    logits = torch.zeros(1, n, 2)
    logits[..., 1] = 5.0  # every point predicted graspable
    normal = torch.tensor([0.0, 0.0, 1.0]).expand(1, n, 3)
    rotation = torch.tensor([1.0, 0.0, 0.0]).expand(1, n, 3)
    pred = GraspNetOutput(torch.rand(1, n), logits, normal, rotation, rotation)
    cb = RerunPredictionCallback(tmp_path, num_samples=1, max_grasps=10)
    path = write_prediction_rrd(tmp_path / "val.rrd", batch, pred, cb, epoch=0)
    binary = _rerun_binary()
    if binary is None:
        pytest.skip("rerun CLI not found")
    listing = subprocess.run(
        [binary, "rrd", "print", str(path)], check=True, capture_output=True, text=True
    ).stdout
    assert "predicted_grasps" in listing and "/cloud" in listing


def _two_grasps():
    """Two top-down grasps of scores 0.9 and 0.4, sorted by score."""
    from graspnet2.geometry.grasp_set import GraspSet

    return GraspSet.create(
        points=[[0.0, 0.0, 0.02], [0.03, 0.0, 0.02]],
        approach=[[0.0, 0.0, 1.0]] * 2,
        opening=[[1.0, 0.0, 0.0]] * 2,
        depth=0.01,
        width=0.05,
        score=[0.9, 0.4],
    )


def test_the_prediction_png_marks_the_first_grasp_not_the_highest_score(tmp_path: Path) -> None:
    from graspnet2.vis.plots.prediction import prediction_title

    # ranked by confidence, the predictor may put a lower score first: the figure follows it
    ranked = _two_grasps()[np.array([1, 0])]
    title = prediction_title(ranked, drawn=2)
    assert "the first (blue) of score 0.400" in title and "0.900" not in title


def test_the_prediction_colours_follow_the_sets_key_not_its_score() -> None:
    import dataclasses

    from graspnet2.vis.gripper_lines import ranked_colours
    from graspnet2.vis.plots.prediction import prediction_title

    # re-ranked (a classifier, or confidence): the first grasp has the lower score
    ranked = dataclasses.replace(_two_grasps()[np.array([1, 0])], rank_key=np.array([0.8, 0.1]))
    assert ranked.score[0] < ranked.score[1]
    colours = ranked_colours(ranked).astype(int)
    assert colours[0, 1] > colours[1, 1] and colours[0, 0] < colours[1, 0]  # greener, less red
    assert "red to green by rank key" in prediction_title(ranked, drawn=2)
    assert "red to green by score" in prediction_title(_two_grasps(), drawn=2)


def test_the_png_and_rrd_writers_colour_the_grasps_by_ranked_colours(
    tmp_path: Path, monkeypatch
) -> None:
    # the writers must not colour by score of their own: each asks ranked_colours for the
    # colours of the set it draws, in the set's order
    import dataclasses

    from graspnet2.geometry.gripper import GripperSpec
    from graspnet2.pipelines.predict import write_prediction_rrd
    from graspnet2.vis import gripper_lines
    from graspnet2.vis.plots.prediction import write_prediction_png

    asked: list[np.ndarray] = []
    real = gripper_lines.ranked_colours

    def spy(grasps):
        asked.append(grasps.ordering_key().copy())
        return real(grasps)

    monkeypatch.setattr(gripper_lines, "ranked_colours", spy)
    ranked = dataclasses.replace(_two_grasps()[np.array([1, 0])], rank_key=np.array([0.8, 0.1]))
    cloud = np.random.default_rng(0).uniform(-0.05, 0.05, (200, 3))
    write_prediction_png(tmp_path / "p.png", cloud, ranked, GripperSpec())
    write_prediction_rrd(tmp_path / "p.rrd", cloud, ranked, GripperSpec(), max_grasps=10)
    assert (tmp_path / "p.png").is_file() and (tmp_path / "p.rrd").is_file()
    assert len(asked) == 2 and all(np.array_equal(k, [0.8, 0.1]) for k in asked)


def test_first_keeps_the_sets_order_where_top_resorts_by_score() -> None:
    from graspnet2.geometry.grasp_set import GraspSet

    ranked = GraspSet.create(
        points=[[0.0, 0.0, 0.02], [0.03, 0.0, 0.02], [0.06, 0.0, 0.02]],
        approach=[[0.0, 0.0, 1.0]] * 3,
        opening=[[1.0, 0.0, 0.0]] * 3,
        depth=0.01,
        width=0.05,
        score=[0.9, 0.5, 0.4],
    )[np.array([2, 0, 1])]
    assert ranked.first(2).score.tolist() == [0.4, 0.9]
    assert ranked.top(2).score.tolist() == [0.9, 0.5]
    assert len(ranked.first(0)) == 0
