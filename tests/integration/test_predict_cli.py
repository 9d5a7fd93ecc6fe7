"""predict.py end to end with a tiny checkpoint: clouds and depth images in, grasp files out."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from graspnet2.inference import (
    CheckpointError,
    DepthInputError,
    GraspSet,
    InputFileError,
)
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.paths import CONFIG_DIR, ROOT_DIR
from graspnet2.pipelines.predict import run
from tests.apps import run_app

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "conf" / "model" / "tiny.yaml"
# small and permissive: the random tiny network predicts low category probabilities. No
# predict.png (a second of matplotlib each) but where a test looks at it.
FAST = [
    "predictor.category_threshold=0.0",
    "predictor.max_candidates=200",
    "rrd_max_grasps=10",
    "png_max_grasps=0",
    "rerank=none",  # the network's grasps as they come (the classifier stage: its own tests)
]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A Lightning-style checkpoint of the real tiny GraspNet, with a sidecar config.yaml."""
    if not TINY.is_file():
        pytest.skip("conf/model/tiny.yaml not found: cannot build a stand-in checkpoint")
    import yaml

    from graspnet2.nn import GraspNet, GraspNetConfig

    torch.manual_seed(0)
    net = GraspNet(GraspNetConfig.from_yaml(TINY))
    run_dir = tmp_path_factory.mktemp("train_run")
    (run_dir / "checkpoints").mkdir()
    path = run_dir / "checkpoints" / "last.ckpt"
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {"lr": 1e-3}}, path)
    (run_dir / "config.yaml").write_text(
        yaml.safe_dump(
            {"model": net.config.to_dict(), "data": {"config": {"preprocess": {"num_points": 512}}}}
        )
    )
    return path


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory) -> Path:
    rng = np.random.default_rng(0)
    ground = np.c_[rng.uniform(-0.1, 0.1, (2000, 2)), np.zeros(2000)]
    top = np.c_[rng.uniform(-0.02, 0.02, (500, 2)), np.full(500, 0.03)]
    path = tmp_path_factory.mktemp("inputs") / "cloud.npy"
    np.save(path, np.concatenate([ground, top]))
    return path


@pytest.fixture(scope="module")
def depth_files(tmp_path_factory) -> tuple[Path, Path]:
    """A rendered uint16 millimetre PNG of a box on the ground and its intrinsics JSON."""
    trimesh = pytest.importorskip("trimesh")
    from PIL import Image

    from graspnet2.geometry.camera import CameraIntrinsics, look_at
    from graspnet2.sim.render import render_depth

    intrinsics = CameraIntrinsics.from_fov(320, 240, 45.0)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.025)
    depth = render_depth(
        [(trimesh.creation.box(extents=(0.04, 0.05, 0.05)), T)],
        look_at([0.2, -0.2, 0.5], [0.0, 0.0, 0.0]),
        intrinsics,
    ).depth
    folder = tmp_path_factory.mktemp("depth")
    png = folder / "depth.png"
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(png)
    intr = folder / "intrinsics.json"
    intr.write_text(
        json.dumps({k: getattr(intrinsics, k) for k in ("width", "height", "fx", "fy", "cx", "cy")})
    )
    return png, intr


def config(*overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="predict", overrides=list(overrides))


def test_cloud_input_writes_every_output(checkpoint, cloud_file, tmp_path) -> None:
    out = tmp_path / "out"
    overrides = [f"checkpoint={checkpoint}", f"input={cloud_file}", f"out={out}", *FAST]
    metrics = run(config(*overrides, "png_max_grasps=10"))
    for name in (
        "predict.png",
        "grasps.npz",
        "grasps.json",
        "grasps_acronym.npz",
        "grasps_graspnet1b.npy",
        "scene.json",
        "predict.rrd",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    grasps = GraspSet.load(out / "grasps.npz")
    assert metrics["num_grasps"] == len(grasps) > 0
    assert metrics["best_score"] == pytest.approx(grasps.best().score)
    np.testing.assert_array_equal(GraspSet.load(out / "grasps.json").poses, grasps.poses)
    assert len(grasps) <= 200 and np.all(np.diff(grasps.score) <= 0)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["predictor"]["preprocess"]["num_points"] == 512  # from the sidecar config
    assert {"preprocess_ms", "network_ms", "approach_ms", "selection_ms", "total_ms"} <= set(
        metrics
    )


def test_the_default_classifier_stage_reorders_the_first_grasps(
    checkpoint, cloud_file, tmp_path
) -> None:
    from graspnet2.baselines.cascade import GraspReranker, RerankConfig

    shipped = ROOT_DIR / "models" / "baselines" / "cascade_classifier.ckpt"
    if not shipped.is_file():
        pytest.skip(f"no cascade classifier at {shipped}")
    base = [f"checkpoint={checkpoint}", f"input={cloud_file}", *FAST[:-1]]
    plain = GraspSet.load(_predict(tmp_path / "plain", *base, "rerank=none") / "grasps.npz")
    out = _predict(tmp_path / "staged", *base, "rerank.top_k=4")
    staged = GraspSet.load(out / "grasps.npz")
    # the network's first 4 grasps, ordered by the key the stage gives them
    assert len(plain) > 4 and len(staged) == 4
    expected = GraspReranker.from_config(RerankConfig(classifier_checkpoint=shipped, top_k=4))(
        plain, np.load(cloud_file)
    )
    np.testing.assert_array_equal(staged.poses, expected.poses)
    np.testing.assert_allclose(staged.rank_key, expected.rank_key)
    assert np.all(np.diff(staged.rank_key) <= 0)
    scene = json.loads((out / "scene.json").read_text())
    assert sorted(map(tuple, staged.points)) == sorted(map(tuple, plain.first(4).points))
    assert scene["rerank"]["top_k"] == 4 and scene["metrics"]["rerank_ms"] > 0
    # a classifier file that is not there is named by its key, before the network runs
    with pytest.raises(ConfigError, match="rerank.classifier_checkpoint"):
        _predict(tmp_path / "bad", *base, f"rerank.classifier_checkpoint={tmp_path}/none.ckpt")
    # a classifier trained for another gripper than the predictor's is refused, with the fix
    with pytest.raises(ConfigError, match="trained for the gripper.*rerank=none"):
        _predict(tmp_path / "franka", *base, "gripper=franka_panda")
    assert not (tmp_path / "bad" / "grasps.npz").exists()


def _predict(out: Path, *overrides: str) -> Path:
    run(config(*overrides, f"out={out}"))
    return out


def test_depth_input_with_an_intrinsics_file(checkpoint, depth_files, tmp_path) -> None:
    png, intrinsics = depth_files
    out = tmp_path / "out"
    metrics = run(
        config(
            f"checkpoint={checkpoint}",
            f"input={png}",
            f"intrinsics={intrinsics}",
            f"out={out}",
            *FAST,
        )
    )
    scene = json.loads((out / "scene.json").read_text())
    assert scene["input_type"] == "depth" and np.array(scene["T_scene_cam"]).shape == (4, 4)
    cloud = np.load(out / "cloud_scene.npy")
    assert metrics["num_points"] == len(cloud) and cloud[:, 2].min() >= -0.005
    # inline camera values instead of the file
    camera = json.loads(intrinsics.read_text())
    inline = [f"camera.{k}={v}" for k, v in camera.items()]
    again = run(
        config(f"checkpoint={checkpoint}", f"input={png}", f"out={tmp_path / 'b'}", *inline, *FAST)
    )
    assert again["num_points"] == metrics["num_points"]


def test_clear_errors(checkpoint, cloud_file, depth_files, tmp_path) -> None:
    png, _ = depth_files
    base = [f"checkpoint={checkpoint}", f"out={tmp_path / 'o'}", *FAST]
    with pytest.raises(InputFileError, match="does not exist"):
        run(config(*base, f"input={tmp_path / 'missing.npy'}"))
    unknown = tmp_path / "cloud.foo"
    unknown.write_text("1 2 3")
    with pytest.raises(InputFileError, match="unknown input file type"):
        run(config(*base, f"input={unknown}"))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    with pytest.raises(InputFileError, match="cannot read"):
        run(config(*base, f"input={broken}"))
    with pytest.raises(DepthInputError, match="intrinsics"):
        run(config(*base, f"input={png}"))
    with pytest.raises(ConfigError, match="checkpoint= is required"):
        run(config(f"input={cloud_file}", f"out={tmp_path / 'o'}"))


@pytest.mark.parametrize(
    "shape, words",
    [
        ((500, 4), "4 columns.*points\\[:, :3\\]"),
        ((500, 2), "only 2 column"),
        ((3, 500), "transposed"),
        ((500, 6), "6 columns"),
    ],
)
def test_a_cloud_of_the_wrong_shape_is_named_not_taken_for_a_depth_image(
    checkpoint, tmp_path, shape, words
) -> None:
    path = tmp_path / "cloud.npy"
    np.save(path, np.random.default_rng(0).uniform(0, 0.1, shape))
    with pytest.raises(InputFileError, match=f"shape {re.escape(str(shape))}.*{words}"):
        run(config(f"checkpoint={checkpoint}", f"input={path}", f"out={tmp_path / 'o'}", *FAST))


@pytest.mark.parametrize(
    "content, words",
    [
        ("{not json", "cannot read intrinsics .* as JSON"),
        ("[1, 2, 3]", "must hold a JSON object"),
        ('{"width": 320, "height": 240, "fx": 300}', "missing \\['fy', 'cx', 'cy'\\]"),
        ('{"width": 320, "height": 240, "K": [[1, 0], [0, 1]]}', "K must be 3 x 3"),
        ('{"width": 320, "height": 240, "fx": -300, "fy": 300, "cx": 160, "cy": 120}', "fx"),
    ],
)
def test_broken_intrinsics_files_are_named(checkpoint, depth_files, tmp_path, content, words):
    png, _ = depth_files
    intrinsics = tmp_path / "intrinsics.json"
    intrinsics.write_text(content)
    with pytest.raises(InputFileError, match=words):
        run(
            config(
                f"checkpoint={checkpoint}",
                f"input={png}",
                f"intrinsics={intrinsics}",
                f"out={tmp_path / 'o'}",
                *FAST,
            )
        )


def test_settings_of_the_wrong_type_or_device_name_the_key(
    checkpoint, cloud_file, tmp_path
) -> None:
    base = [f"checkpoint={checkpoint}", f"input={cloud_file}", f"out={tmp_path / 'o'}", *FAST]
    with pytest.raises(ConfigError, match="predictor.max_candidates='abc': expected an integer"):
        run(config(*base, "predictor.max_candidates=abc"))
    with pytest.raises(ConfigError, match="predictor.collision_check='maybe': expected true"):
        run(config(*base, "predictor.collision_check=maybe"))
    with pytest.raises(ConfigError, match="predictor.approach.d_max_m='far'"):
        run(config(*base, "predictor.approach.d_max_m=far"))
    with pytest.raises(ConfigError, match="predictor.nms_dist: unknown key.*nms_distance_m"):
        run(config(*base, "+predictor.nms_dist=0.1"))
    with pytest.raises(ConfigError, match="predictor.device='gpu0' is not a torch device"):
        run(config(*base, "predictor.device=gpu0"))
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="predictor.device=cuda: .* has no CUDA"):
            run(config(*base, "predictor.device=cuda"))


def test_a_file_that_is_not_a_checkpoint_is_named_without_unsafe_advice(
    cloud_file, checkpoint, tmp_path
) -> None:
    real = checkpoint.read_bytes()
    cases = {
        "text.ckpt": (b"hello, I am not a checkpoint\n", "not a PyTorch checkpoint"),
        "empty.ckpt": (b"", "is empty"),
        "cut.ckpt": (real[: len(real) // 2], "cut short"),
        "page.ckpt": (b"<!DOCTYPE html><html>404</html>", "HTML page"),
        "lfs.ckpt": (
            b"version https://git-lfs.github.com/spec/v1\noid sha256:ab\n",
            "git lfs pull",
        ),
    }
    arrays = tmp_path / "arrays.ckpt"
    with open(arrays, "wb") as handle:
        np.savez(handle, points=np.zeros((3, 3)))
    for name, (data, _) in cases.items():
        (tmp_path / name).write_bytes(data)
    for path, words in [(tmp_path / n, w) for n, (_, w) in cases.items()] + [
        (arrays, "zip archive but not a PyTorch checkpoint")
    ]:
        with pytest.raises(CheckpointError, match=words) as info:
            run(config(f"checkpoint={path}", f"input={cloud_file}", f"out={tmp_path / 'o'}"))
        assert "trust" not in str(info.value), path.name


def test_the_hydra_app_runs(checkpoint, cloud_file, tmp_path) -> None:
    out = tmp_path / "cli"
    result = run_app(
        REPO / "predict.py",
        f"checkpoint={checkpoint}",
        f"input={cloud_file}",
        f"out={out}",
        f"paths.output_dir={tmp_path / 'runs'}",
        *FAST,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert len(GraspSet.load(out / "grasps.npz")) > 0


def test_a_checkpoint_written_by_train_py(cloud_file, tmp_path) -> None:
    """The real format: Lightning's checkpoint (no network config inside) + run_dir/config.yaml."""
    if not TINY.is_file():
        pytest.skip("conf/model/tiny.yaml not found")
    from graspnet2.data.synthetic import write_synthetic_dataset
    from graspnet2.pipelines.train import run as train

    root = tmp_path / "data"
    write_synthetic_dataset(
        root, scenes={"train": 2, "val": 1, "test": 1}, num_points=400, scenes_per_shard=1
    )
    overrides = [
        f"data.config.root={root}",
        f"paths.output_dir={tmp_path}",
        f"run_dir={tmp_path / 'run'}",
        "model=tiny",
        "data.config.batch_size=2",
        "data.config.num_workers=0",
        "data.config.preprocess.num_points=256",
        "callbacks.rerun_predictions.num_samples=1",
        "generate_if_missing.enabled=false",
        "trainer.max_epochs=1",
        "test=false",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        train(compose(config_name="train", overrides=overrides))
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    metrics = run(
        config(f"checkpoint={ckpt}", f"input={cloud_file}", f"out={tmp_path / 'o'}", *FAST)
    )
    scene = json.loads((tmp_path / "o" / "scene.json").read_text())
    assert scene["predictor"]["preprocess"]["num_points"] == 256
    assert metrics["num_grasps"] > 0
    # the release export reads it with the safe loader (RNG states and hparams included)
    release = tmp_path / "release.ckpt"
    export = REPO / "scripts" / "export_checkpoint.py"
    done = run_app(export, ckpt, release)
    assert done.returncode == 0, done.stderr[-2000:]
    torch.load(release, weights_only=True)
    # the calibrated threshold: RAHP's target, else the one of --precision
    calibration = tmp_path / "calibration.json"
    calibration.write_text(json.dumps({
        "category_threshold": None, "target_precision": 0.99,
        "thresholds_at_precision": {"0.99": None, "0.95": 0.81, "0.9": 0.62, "0.5": 0.07},
    }))  # fmt: skip
    for extra, want in (([], None), (["--precision", "0.9"], 0.62)):
        done = run_app(export, ckpt, release, "--calibration", calibration, *extra)
        assert done.returncode == 0, done.stderr[-2000:]
        hp = torch.load(release, weights_only=True)["hyper_parameters"]
        if want is None:  # 99 % never reached: the training's threshold stays, and it says so
            assert "never reached" in done.stdout and hp["category_threshold"] == 0.5
        else:
            assert hp["category_threshold"] == want
    bad = run_app(export, ckpt, release, "--calibration", calibration, "--precision", "0.8")
    assert bad.returncode != 0 and "thresholds at" in bad.stderr
    junk = tmp_path / "run" / "checkpoints" / "junk.ckpt"
    junk.write_text("not a checkpoint")
    bad = run_app(export, junk, release)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
    assert "is not a PyTorch checkpoint" in bad.stderr
    torch.load(release, weights_only=True)  # the earlier release is untouched


def test_an_unwritable_out_is_named_before_any_work(checkpoint, cloud_file, tmp_path) -> None:
    from graspnet2.atomic import OutputWriteError

    a_file = tmp_path / "taken"
    a_file.write_text("x")
    for out, words in ((a_file, "is an existing file, not a folder"), (a_file / "sub", "taken")):
        with pytest.raises(OutputWriteError, match=words):
            run(config(f"checkpoint={checkpoint}", f"input={cloud_file}", f"out={out}", *FAST))
    assert a_file.read_text() == "x"


def test_a_full_disk_is_named_and_leaves_no_cut_file(
    checkpoint, cloud_file, tmp_path, monkeypatch
) -> None:
    """ENOSPC while the recording is written: an error naming the file, no predict.rrd, and
    no hang (rerun's streaming writer retried the write forever)."""
    import errno

    import graspnet2.vis.recording as recording
    from graspnet2.atomic import OutputWriteError

    real = recording.atomic_open

    def full(path, mode="wb", **kw):
        if str(path).endswith(".rrd"):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, mode, **kw)

    monkeypatch.setattr(recording, "atomic_open", full)
    out = tmp_path / "o"
    with pytest.raises(OutputWriteError, match=r"predict\.rrd.*No space left on device"):
        run(config(f"checkpoint={checkpoint}", f"input={cloud_file}", f"out={out}", *FAST))
    assert not (out / "predict.rrd").exists()
    assert not [p for p in out.iterdir() if p.suffix == ".tmp"]


@pytest.mark.parametrize("content", ["random", "pickled", "npz_random"])
def test_a_file_that_is_not_an_array_is_named_without_unsafe_advice(
    checkpoint, tmp_path, content
) -> None:
    path = tmp_path / ("cloud.npz" if content.startswith("npz") else "cloud.npy")
    if content == "pickled":
        np.save(path, np.array([{"x": 1}, None], dtype=object), allow_pickle=True)
        words = "holds pickled Python objects, not a plain numeric array"
    else:
        path.write_bytes(np.random.default_rng(0).bytes(300))
        words = f"is not a readable {path.suffix} array file"
    with pytest.raises(InputFileError, match=words) as info:
        run(config(f"checkpoint={checkpoint}", f"input={path}", f"out={tmp_path / 'o'}", *FAST))
    assert "allow_pickle" not in str(info.value)


def test_checkpoints_of_the_wrong_kind_say_what_they_are(tmp_path) -> None:
    from graspnet2.baselines.errors import BaselineError
    from graspnet2.baselines.planners import load_baseline
    from graspnet2.inference import GraspPredictor

    repo = Path(__file__).resolve().parents[2]
    gqcnn = repo / "models" / "baselines" / "gqcnn.ckpt"
    with pytest.raises(CheckpointError, match=r"gqcnn baseline checkpoint.*grasp_planner=gqcnn"):
        GraspPredictor.from_checkpoint(gqcnn)
    with pytest.raises(CheckpointError, match="is a folder, not a checkpoint file.*release_last"):
        GraspPredictor.from_checkpoint(repo / "models")
    with pytest.raises(BaselineError, match="graspnet2 network checkpoint.*grasp_planner=network"):
        load_baseline(repo / "models" / "graspnet2_cpu.ckpt")
    with pytest.raises(BaselineError, match="is a folder"):
        load_baseline(tmp_path)
