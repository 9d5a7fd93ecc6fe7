"""One set of predictor defaults: the Python API, predict.py and the evaluation planner agree.

The same cloud once gave 1024 grasps through the API and 81 through the CLI, because
each repeated different values. Now PredictorConfig's own defaults are composed into the
`predictor` config group (pipelines/predictor_node.py); these tests hold them together on the
shipped checkpoint and the example YCB cloud.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from graspnet2.eval.grasp_planner import PlannerInput
from graspnet2.inference import (
    PAPER_CATEGORY_THRESHOLD,
    DepthInputConfig,
    GraspPredictor,
    GraspSet,
    PredictorConfig,
)
from graspnet2.pipelines.config import to_container
from graspnet2.pipelines.grasp_planners import build_planner
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.predict import run

REPO = Path(__file__).resolve().parents[2]
CHECKPOINT = REPO / "models" / "graspnet2_cpu.ckpt"
CLOUD = REPO / "examples" / "ycb_scene_cloud.npy"

pytestmark = pytest.mark.skipif(
    not (CHECKPOINT.is_file() and CLOUD.is_file()), reason="shipped checkpoint or example missing"
)


def compose_config(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.fixture(scope="module")
def api() -> GraspPredictor:
    import torch

    torch.set_num_threads(1)
    return GraspPredictor.from_checkpoint(CHECKPOINT)


def test_the_api_defaults_are_the_class_defaults(api) -> None:
    # only the training run's preprocessing and the checkpoint's threshold come from the file
    expected = dataclasses.replace(
        PredictorConfig(),
        preprocess=api.config.preprocess,
        category_threshold=api.config.category_threshold,
    )
    assert api.config == expected
    assert api.config.collision_check and api.config.nms and api.config.refine_normals
    assert api.config.min_depth_m == 0.01


def _default_reranker():
    """The classifier stage predict.py and grasp_planner=cascade apply by default."""
    from graspnet2.baselines.cascade import GraspReranker, RerankConfig
    from graspnet2.pipelines.config import to_dataclass

    node = compose_config("predict").rerank
    return GraspReranker.from_config(to_dataclass(RerankConfig, node, "rerank"))


def test_cli_and_evaluation_planner_get_the_api_settings_and_grasps(api, tmp_path) -> None:
    cloud = np.load(CLOUD)
    grasps = api.predict(cloud)
    assert len(grasps) > 0
    # predict.py with no predictor overrides: the API's grasps, re-ranked by the default stage
    reranked = _default_reranker()(grasps, cloud, seed=api.config.seed)
    assert 0 < len(reranked) <= 32
    # the stage's point subsampling follows the seed it is given (predict.py passes the
    # predictor's, the cascade planner the observation's)
    other = _default_reranker()(grasps, cloud, seed=7)
    assert not np.allclose(other.rank_key, reranked.rank_key)
    out = tmp_path / "cli"
    run(compose_config("predict", f"checkpoint={CHECKPOINT}", f"input={CLOUD}", f"out={out}"))
    cli = GraspSet.load(out / "grasps.npz")
    np.testing.assert_array_equal(cli.poses, reranked.poses)
    np.testing.assert_array_equal(cli.score, reranked.score)
    # rerank=none: the API's grasps themselves, all of them, in its order
    out = tmp_path / "cli_none"
    run(
        compose_config(
            "predict", f"checkpoint={CHECKPOINT}", f"input={CLOUD}", f"out={out}", "rerank=none"
        )
    )
    plain = GraspSet.load(out / "grasps.npz")
    assert len(plain) == len(grasps)
    np.testing.assert_array_equal(plain.poses, grasps.poses)
    # the evaluation planner (the cascade by default): the same settings, the checkpoint's
    # threshold included, and the same grasps ...
    cfg = compose_config("evaluate")
    planner = build_planner(cfg.grasp_planner)
    assert planner.network.predictor.config == api.config
    np.testing.assert_array_equal(planner.network.predictor.predict(cloud).poses, grasps.poses)
    # ... but while RAHP sweeps the threshold, its floor (rahp.sweep_threshold)
    from graspnet2.pipelines.evaluate import rahp_planner_node

    swept = build_planner(rahp_planner_node(cfg)).network.predictor.config
    assert swept == dataclasses.replace(api.config, category_threshold=0.05)
    kept = compose_config("evaluate", "rahp.sweep_threshold=null")
    assert build_planner(rahp_planner_node(kept)).network.predictor.config == api.config
    node = to_container(cfg.grasp_planner)
    # the planner itself is what clutter removal and RAHP call (a __call__ lost to a bad edit
    # once: nothing else here called it)
    planned = build_planner(node)(PlannerInput(points_scene=cloud))
    np.testing.assert_array_equal(planned.poses, reranked.poses)
    network = build_planner(compose_config("evaluate", "grasp_planner=network").grasp_planner)
    np.testing.assert_array_equal(network(PlannerInput(points_scene=cloud)).poses, grasps.poses)


def test_the_paper_preset(api) -> None:
    paper = GraspPredictor.from_checkpoint(CHECKPOINT, preset="paper")
    assert paper.config == PredictorConfig.paper(preprocess=api.config.preprocess)
    c = paper.config
    assert c.category_threshold == PAPER_CATEGORY_THRESHOLD
    assert not (c.refine_normals or c.refine_rotation or c.collision_check or c.nms)
    assert c.min_depth_m is None and c.approach.clearance_m == 0.0
    # the CLI's predictor=paper gives the same config
    cfg = compose_config("predict", f"checkpoint={CHECKPOINT}", "predictor=paper")
    from graspnet2.pipelines.predict import predictor_overrides

    cli = GraspPredictor.from_checkpoint(CHECKPOINT, **predictor_overrides(cfg.predictor))
    assert cli.config == paper.config


def test_the_predict_config_repeats_no_depth_defaults() -> None:
    cfg = compose_config("predict")
    defaults = dataclasses.asdict(DepthInputConfig())
    for key, value in to_container(cfg.depth).items():
        assert defaults[key] == value, key


def test_predict_writes_a_png_of_top_and_side_views(tmp_path) -> None:
    from PIL import Image

    out = tmp_path / "png"
    run(
        compose_config(
            "predict", f"checkpoint={CHECKPOINT}", f"input={CLOUD}", f"out={out}", "torch_threads=1"
        )
    )
    png = out / "predict.png"
    assert png.is_file() and (out / "predict.rrd").is_file()
    with Image.open(png) as image:
        assert image.format == "PNG" and image.width > 2 * image.height * 0.9


def test_scripts_compose_the_planner_as_evaluate_py_does() -> None:
    # bench/clutter.py and scripts/agreement_study.py build their planners from this node
    from graspnet2.pipelines.grasp_planners import composed_planner_node

    node = composed_planner_node("cascade")
    assert node == to_container(compose_config("evaluate").grasp_planner)
    turned = composed_planner_node("network", ["grasp_planner.predictor.symmetry_passes=4"])
    assert build_planner(turned).predictor.config.symmetry_passes == 4
