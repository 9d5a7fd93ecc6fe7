"""Prediction pipeline: ``run(cfg)`` loads a checkpoint and an input file, predicts, writes files.

Inputs: a scene-frame cloud (.npy / .npz / .ply / .pcd / .xyz) or a depth image (.png / .tif /
.npy) with camera intrinsics (paper VI.B pre-processing, ``inference/depth_input.py``).
Outputs in ``cfg.out``: ``grasps.npz`` and ``grasps.json`` (scene frame, best first: the
classifier stage's order, ``rerank``, or the predictor's ``rank_by`` with ``rerank=none``), the
ACRONYM and GraspNet-1Billion exports, ``scene.json`` (input, camera pose, timings) and
``predict.rrd`` (the cloud and the top grasps coloured red to green by their rank) and
``predict.png`` (top and side views with the best grasps drawn). Returns the number
of grasps, the best score and the stage timings.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import DictConfig

from graspnet2.atomic import OutputWriteError, atomic_open, atomic_write_json, ensure_writable_dir
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference.depth_input import DepthInputConfig, cloud_from_depth
from graspnet2.inference.io import (
    input_kind,
    intrinsics_from_dict,
    load_cloud,
    load_depth,
    load_intrinsics,
)
from graspnet2.inference.predictor import GraspPredictor
from graspnet2.pipelines import predictor_node  # noqa: F401 (registers the predictor group)
from graspnet2.pipelines.config import (
    ConfigError,
    check_device,
    check_values,
    to_container,
    to_dataclass,
    validate_config,
)
from graspnet2.plain import to_plain
from graspnet2.typecheck import dataclass_in, type_hints

if TYPE_CHECKING:
    import rerun as rr

    from graspnet2.baselines.cascade import GraspReranker

log = logging.getLogger(__name__)


def predictor_overrides(node: Any, where: str = "predictor") -> dict[str, Any]:
    """``from_checkpoint`` keyword arguments from the ``predictor`` node: its ``preset`` and
    PredictorConfig fields (nested approach / rotation / preprocess); conf group ``predictor``
    (``pipelines/predictor_node.py``).

    Raises:
        ConfigError: an unknown key, a value of the wrong type or a device this machine does
            not have, named as ``where.key``.
    """
    from graspnet2.inference.predictor_config import PredictorConfig

    values = dict(to_container(node) or {})
    if values.get("category_threshold") is None:  # null: the checkpoint's, else 0.5
        values.pop("category_threshold", None)
    # the nested settings (approach, rotation, workspace, crop_edges, preprocess): their classes
    hints = type_hints(PredictorConfig)
    nested = {k: cls for k, hint in hints.items() if (cls := dataclass_in(hint)) is not None}
    if not nested:  # unresolvable hints would leave the nested settings as plain mappings
        raise ConfigError(f"{where}: PredictorConfig's nested settings could not be resolved")
    flat = {k: v for k, v in values.items() if k not in nested and k != "preset"}
    check_values(PredictorConfig, flat, where)
    for name, cls in nested.items():
        if name in values:
            values[name] = to_dataclass(cls, values[name], f"{where}.{name}")
    if values.get("device") is not None:
        check_device(values["device"], f"{where}.device")
    return values


def camera_intrinsics(cfg: DictConfig) -> CameraIntrinsics | None:
    """The depth camera: ``intrinsics`` (a JSON file) or the ``camera`` values; None if neither."""
    if cfg.get("intrinsics"):
        return load_intrinsics(cfg.intrinsics)
    values = {k: v for k, v in (to_container(cfg.get("camera")) or {}).items() if v is not None}
    if not values:
        return None
    return intrinsics_from_dict(values, "camera")


def write_prediction_rrd(
    path: Path,
    points_scene: np.ndarray,
    grasps: GraspSet,
    gripper: GripperSpec,
    max_grasps: int,
    T_scene_cam: np.ndarray | None = None,
    intrinsics: CameraIntrinsics | None = None,
) -> Path:
    """An .rrd of the cloud, the top ``max_grasps`` grasps (red to green by their rank key, the
    best one blue and thicker) and the camera when known.
    """
    from graspnet2.vis.recording import rrd_file

    with rrd_file("graspnet2_predict", path) as rec:
        _log_cloud(rec, points_scene)
        _log_top_grasps(rec, grasps, gripper, max_grasps)
        if T_scene_cam is not None:
            _log_camera(rec, T_scene_cam, intrinsics)
    return path


def _log_cloud(rec: rr.RecordingStream, points_scene: np.ndarray) -> None:
    """The scene cloud, grey and lighter with height."""
    import rerun as rr

    z = points_scene[:, 2]
    level = (90 + 130 * np.clip(z / max(float(z.max()), 1e-3), 0, 1)).astype(np.uint8)
    rec.log(
        "scene/cloud",
        rr.Points3D(points_scene, colors=np.repeat(level[:, None], 3, axis=1), radii=0.0008),
    )


def _log_top_grasps(
    rec: rr.RecordingStream, grasps: GraspSet, gripper: GripperSpec, max_grasps: int
) -> None:
    """The first ``max_grasps`` grasps coloured by the key the set is ordered by (its rank_key,
    else its score) and labelled with their score, their points and the first grasp: the set's
    own order (the predictor's ``rank_by``, or the classifier stage's), the one a robot executes
    first.
    """
    import rerun as rr

    from graspnet2.vis.gripper_lines import grasp_outlines, ranked_colours

    top = grasps.first(max_grasps)
    if not len(top):
        return
    strips = grasp_outlines(top.poses, gripper, top.width)
    colours = np.repeat(ranked_colours(top), 2, axis=0)
    labels = [f"{s:.2f}" for s in np.repeat(top.score, 2)]
    rec.log("scene/grasps", rr.LineStrips3D(strips, colors=colours, radii=0.0004, labels=labels))
    best = grasps[0]
    rec.log(
        "scene/best_grasp",
        rr.LineStrips3D(
            grasp_outlines(best.pose[None], gripper, np.array([best.width])),
            colors=(40, 90, 255),
            radii=0.0009,
            labels=[f"best {best.score:.3f}", ""],
        ),
    )
    rec.log("scene/grasp_points", rr.Points3D(top.points, colors=colours[::2], radii=0.0015))


def _log_camera(
    rec: rr.RecordingStream, T_scene_cam: np.ndarray, intrinsics: CameraIntrinsics | None
) -> None:
    """The camera pose in the scene and, when known, its pinhole."""
    import rerun as rr

    rec.log(
        "scene/camera",
        rr.Transform3D(translation=T_scene_cam[:3, 3], mat3x3=T_scene_cam[:3, :3]),
    )
    if intrinsics is not None:
        rec.log(
            "scene/camera",
            rr.Pinhole(
                image_from_camera=intrinsics.K,
                width=intrinsics.width,
                height=intrinsics.height,
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.05,
            ),
        )


@dataclass(frozen=True)
class _SceneInput:
    """The scene-frame cloud to predict on and, for a depth image, its camera."""

    points: np.ndarray
    T_scene_cam: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None
    #: scene.json's entries about the input (depth: camera pose, plane, intrinsics, settings)
    record: dict[str, Any] = field(default_factory=dict)


def run(cfg: DictConfig) -> dict[str, float]:
    """Predict grasps for ``cfg.input`` with ``cfg.checkpoint`` and write them to ``cfg.out``.

    Returns:
        ``num_grasps``, ``best_score`` (0 when there is none), ``num_points`` (scene cloud)
        and the stage timings in milliseconds.

    Raises:
        ConfigError: no checkpoint, input or output directory given.
        graspnet2.inference errors: unreadable files, missing intrinsics, bad clouds.
    """
    validate_config(cfg)
    _check_required_keys(cfg)
    out = ensure_writable_dir(Path(cfg.out), "out")
    kind = input_kind(cfg.input, cfg.get("input_type", "auto"))
    predictor = _build_predictor(cfg)
    reranker = _build_reranker(cfg, predictor.gripper)  # before any work: a bad file is named
    scene: dict[str, Any] = {
        "input": str(cfg.input),
        "input_type": kind,
        "checkpoint": str(cfg.checkpoint),
        "gripper": predictor.gripper.to_dict(),
        "predictor": to_plain(dataclasses.asdict(predictor.config)),
    }
    scene_input = _depth_input(cfg, out) if kind == "depth" else _SceneInput(load_cloud(cfg.input))
    scene.update(scene_input.record)
    points = scene_input.points
    grasps, timings = predictor.predict_timed(points)
    rerank_ms = 0.0
    if reranker is not None:
        t0 = time.perf_counter()
        grasps = reranker(grasps, points, seed=int(predictor.config.seed))
        rerank_ms = 1000.0 * (time.perf_counter() - t0)
    scene["rerank"] = None if reranker is None else to_plain(to_container(cfg.rerank))
    metrics = _write_outputs_naming_failures(cfg, out, scene_input, grasps, timings, predictor)
    metrics["rerank_ms"] = rerank_ms
    scene.update(
        num_points=len(points),
        metrics=metrics,
        below_threshold=grasps.below_threshold,
        note=grasps.note,
    )
    atomic_write_json(out / "scene.json", scene, indent=1)
    _log_prediction(grasps, metrics, len(points), timings, out)
    return metrics


def _check_required_keys(cfg: DictConfig) -> None:
    """Refuse a run without a checkpoint, an input or an output directory."""
    for key in ("checkpoint", "input", "out"):
        if not cfg.get(key):
            raise ConfigError(
                f"{key}= is required: python predict.py checkpoint=PATH.ckpt input=FILE out=DIR"
            )


def _build_predictor(cfg: DictConfig) -> GraspPredictor:
    """The predictor of ``cfg.checkpoint`` with the config's gripper and predictor settings."""
    if cfg.get("torch_threads"):
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    gripper = to_dataclass(GripperSpec, cfg.gripper, "gripper") if cfg.get("gripper") else None
    return GraspPredictor.from_checkpoint(
        cfg.checkpoint,
        gripper=gripper,
        trusted=bool(cfg.get("trust_checkpoint", False)),
        **predictor_overrides(cfg.get("predictor")),
    )


def _build_reranker(cfg: DictConfig, gripper: GripperSpec) -> GraspReranker | None:
    """The classifier stage of ``cfg.rerank`` (conf/rerank/), or None where it names no
    classifier checkpoint (``rerank=none``).

    Raises:
        ConfigError: a missing or foreign classifier file, bad settings, or a classifier
            trained for another gripper than the predictor's (it would judge the grasps by
            the points between other fingers).
    """
    from graspnet2.baselines.cascade import GraspReranker, RerankConfig
    from graspnet2.baselines.errors import BaselineError

    node = to_container(cfg.get("rerank")) or {}
    if node.get("classifier_checkpoint") is None:
        return None
    config = to_dataclass(RerankConfig, node, "rerank")
    try:
        reranker = GraspReranker.from_config(config)
    except BaselineError as exc:  # a missing or foreign classifier file, named as the key
        raise ConfigError(f"rerank.classifier_checkpoint: {exc}") from exc
    if reranker.gripper != gripper:
        raise ConfigError(
            f"rerank.classifier_checkpoint {config.classifier_checkpoint} was trained for the "
            f"gripper {reranker.gripper.to_dict()}, the predictor plans for "
            f"{gripper.to_dict()}: train a classifier for it (+experiment=cascade_classifier) "
            "or predict without the stage (rerank=none)"
        )
    return reranker


def _depth_input(cfg: DictConfig, out: Path) -> _SceneInput:
    """The scene cloud of the depth image ``cfg.input``, also written as cloud_scene.npy."""
    intrinsics = camera_intrinsics(cfg)
    depth_config = to_dataclass(DepthInputConfig, cfg.get("depth"), "depth")
    scene_cloud = cloud_from_depth(load_depth(cfg.input), intrinsics, depth_config)
    points = scene_cloud.points_scene
    T_scene_cam = scene_cloud.T_scene_cam
    with atomic_open(out / "cloud_scene.npy", "wb") as handle:
        np.save(handle, points)
    record = {
        "T_scene_cam": T_scene_cam.tolist(),
        "plane_model_cam": scene_cloud.plane_model.tolist(),
        "num_plane_inliers": scene_cloud.num_plane_inliers,
        "intrinsics": dataclasses.asdict(intrinsics) if intrinsics else None,
        "depth": dataclasses.asdict(depth_config),
    }
    return _SceneInput(points, T_scene_cam, intrinsics, record)


def _write_outputs_naming_failures(
    cfg: DictConfig,
    out: Path,
    scene_input: _SceneInput,
    grasps: GraspSet,
    timings: Any,
    predictor: GraspPredictor,
) -> dict[str, float]:
    """:func:`_write_outputs`, an OS error raised as an OutputWriteError naming the file."""
    try:
        return _write_outputs(
            cfg,
            out,
            scene_input.points,
            grasps,
            timings,
            predictor,
            scene_input.T_scene_cam,
            scene_input.intrinsics,
        )
    except OutputWriteError:
        raise
    except OSError as exc:  # every file is written atomically: none is left half-written
        where = exc.filename or out
        raise OutputWriteError(f"cannot write {where}: {exc.strerror or exc}") from exc


def _log_prediction(
    grasps: GraspSet, metrics: dict[str, float], num_points: int, timings: Any, out: Path
) -> None:
    """One log line: the grasps, whether they pass the category threshold, and the time."""
    status = ""
    if grasps.below_threshold:
        status = " BELOW THE CATEGORY THRESHOLD"
    if grasps.note:
        status += f" ({grasps.note})"
    log.info(
        "%d grasps%s (best score %.3f) from %d points in %d window(s), %.0f ms; written to %s",
        len(grasps),
        status,
        metrics["best_score"],
        num_points,
        timings.num_windows,
        timings.total_ms,
        out,
    )


def _write_outputs(
    cfg: DictConfig,
    out: Path,
    points: np.ndarray,
    grasps: GraspSet,
    timings: Any,
    predictor: GraspPredictor,
    T_scene_cam: np.ndarray | None,
    intrinsics: CameraIntrinsics | None,
) -> dict[str, float]:
    """The grasp files, the .rrd and the PNG (each atomic); the run's metrics."""
    grasps.save(out / "grasps.npz")
    grasps.save(out / "grasps.json")
    exports = cfg.get("exports") or {}
    if exports.get("acronym", True):
        grasps.save_acronym(
            out / "grasps_acronym.npz", float(exports.get("acronym_hand_offset_m", 0.1034))
        )
    if exports.get("graspnet1b", True):
        grasps.save_graspnet1b(out / "grasps_graspnet1b.npy")
    write_prediction_rrd(
        out / "predict.rrd",
        points,
        grasps,
        predictor.gripper,
        int(cfg.get("rrd_max_grasps", 50)),
        T_scene_cam,
        intrinsics,
    )
    if cfg.get("png_max_grasps", 10):
        from graspnet2.vis.plots import write_prediction_png

        write_prediction_png(
            out / "predict.png", points, grasps, predictor.gripper, int(cfg.png_max_grasps)
        )
    metrics = {
        "num_grasps": float(len(grasps)),
        "best_score": float(grasps.best().score) if len(grasps) else 0.0,
        "num_points": float(len(points)),
        "below_threshold": float(grasps.below_threshold),
        "num_windows": float(timings.num_windows),
        **{k: v for k, v in timings.as_dict().items() if k.endswith("_ms")},
    }
    return metrics
