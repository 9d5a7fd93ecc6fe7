"""GraspPredictor: a scene cloud in, a sorted GraspSet out (paper V and VI.B).

``predict(points)`` runs, for a cloud in the scene frame (metres, z up, ground plane z = 0 under
the workspace, as ``cloud_from_depth`` produces):

1. validation: shape and dtype, emptiness, NaN/inf, millimetres, a cloud that is not in the
   scene frame (:func:`check_scene_cloud`);
2. the evaluation preprocessing (``graspnet2.data.transforms``): centre at the mean of all N
   points, divide by M = 0.33, resample to 8192 points with ``stable_resample_indices`` (a
   subset chosen by a priority hashed from each point's position, so points added or removed
   elsewhere leave the rest of the subset as it was; every point plus repeats for a smaller
   cloud), seeded by ``PredictorConfig.seed`` so a cloud always gives the same grasps;
3. the network, in ``torch.inference_mode``;
4. selection: points whose category probability exceeds the threshold, by decreasing score
   (one per input point when the resampling repeated points; at most ``max_candidates``),
   r orthogonalised against n in float64;
5. eq. 4's approach distance d against the observed cloud (``geometry/approach.py``; the
   input points, a seeded subset of at most ``geometry_max_points`` of them);
6. optional minimum approach distance, collision filter and non-maximum suppression, the
   measured width, ``max_grasps``.

Grasp points are the input points the network saw (float64, scene frame); directions are
unchanged by the centring and uniform scaling.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from graspnet2.data.transforms import PreprocessConfig, stable_resample_indices
from graspnet2.devices import device_problem
from graspnet2.geometry.approach import CloudIndex
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference.alternatives import bin_alternatives, with_alternatives
from graspnet2.inference.cloud_checks import check_scene_cloud
from graspnet2.inference.crop_edges import extend_crop_edges
from graspnet2.inference.errors import InferenceConfigError, InferenceError
from graspnet2.inference.postprocess import (
    CandidatePlan,
    PointPredictions,
    build_grasps,
    rank_candidates,
)
from graspnet2.inference.predictor_config import PredictorConfig
from graspnet2.inference.workspace import Window, Workspace, find_workspace
from graspnet2.nn.heads import rotation_confidence
from graspnet2.nn.symmetries import symmetric_output

log = logging.getLogger(__name__)

#: The geometry cloud of a windowed cloud reaches this far past its windows: farther than
#: any gripper of graspnet2 reaches from its grasp point (half a 85 mm opening plus a finger).
_GEOMETRY_MARGIN_M = 0.06


@dataclass(frozen=True)
class StageTimings:
    """Wall-clock milliseconds of one :meth:`GraspPredictor.predict_timed` call.

    Attributes:
        preprocess_ms: validation, the workspace (ground, objects, windows), centring,
            scaling, resampling, tensor copies, the geometry index.
        network_ms: the forward passes, one per window (and the copy of outputs to numpy).
        approach_ms: thresholding, n, r and eq. 4 (with the below-threshold fall-back, when
            it ran).
        selection_ms: depth and collision filters, NMS, width, the GraspSet.
        total_ms: all of it.
        num_candidates: above-threshold points that went through eq. 4.
        num_grasps: grasps returned.
        rotation_ms: the part of ``approach_ms`` spent refining r (0 when off).
        num_windows: network windows the cloud was read as (``inference/workspace.py``).
    """

    preprocess_ms: float
    network_ms: float
    approach_ms: float
    selection_ms: float
    total_ms: float
    num_candidates: int
    num_grasps: int
    rotation_ms: float = 0.0
    num_windows: int = 1

    def as_dict(self) -> dict[str, float]:
        """The timings as a flat dict of floats (counts included), for logs and JSON."""
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True, eq=False)
class PreparedCloud:
    """A cloud as the network sees it (the training preprocessing without jitter).

    Attributes:
        points_net: (P, 3) float32 centred, scaled, resampled points.
        index: (P,) int64 row of each in the input cloud.
        centroid_m: (3,) the subtracted mean, metres.
        scale_m: M, metres per unit.
    """

    points_net: np.ndarray
    index: np.ndarray
    centroid_m: np.ndarray
    scale_m: float


class GraspPredictor:
    """Points in, grasps out: the network plus the paper's pre- and post-processing.

    Args:
        net: a network whose ``forward(points (B, N, 3) float32, scaled frame)`` returns a
            ``graspnet2.nn.GraspNetOutput`` (score, category_logits, normal, rotation,
            rotation_projected; property category_prob). Put in eval mode and on
            ``config.device``.
        config: pre- and post-processing; defaults to :class:`PredictorConfig`.
        gripper: the gripper of eq. 4, the width and the collision test (default: the paper's
            60 mm gripper).
    """

    def __init__(
        self,
        net: nn.Module,
        config: PredictorConfig | None = None,
        gripper: GripperSpec | None = None,
    ) -> None:
        if config is not None and not isinstance(config, PredictorConfig):
            raise InferenceConfigError(
                f"config must be a PredictorConfig, got {type(config).__name__}: build one with "
                "PredictorConfig(**values), or pass the values to from_checkpoint(path, **values)"
            )
        if gripper is not None and not isinstance(gripper, GripperSpec):
            raise InferenceConfigError(
                f"gripper must be a GripperSpec, got {type(gripper).__name__} "
                "(GripperSpec.from_plain / from_yaml build one)"
            )
        self.config = config or PredictorConfig()
        self.gripper = gripper or GripperSpec()
        problem = device_problem(self.config.device)
        if problem is not None:
            raise InferenceConfigError(
                f"PredictorConfig.device={self.config.device!r} (predictor.device on the "
                f"command line): {problem}"
                + ("" if problem.startswith("is not") else "; use device='cpu'")
            )
        self.device = torch.device(self.config.device)
        self.net = net.to(self.device).eval()
        backbone = getattr(getattr(net, "config", None), "backbone", None)
        if backbone is not None and hasattr(backbone, "min_points"):
            need = int(backbone.min_points())
            if self.config.preprocess.num_points < need:
                raise InferenceConfigError(
                    f"preprocess.num_points={self.config.preprocess.num_points} is below the "
                    f"{need} points the network's first SA stage samples"
                )

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        *,
        gripper: GripperSpec | None = None,
        config: PredictorConfig | None = None,
        net_config: Any | None = None,
        trusted: bool = False,
        preset: str = "default",
        **overrides: Any,
    ) -> GraspPredictor:
        """A predictor for a trained checkpoint (formats: ``inference/checkpoint.py``).

        The defaults are the best measured settings (:class:`PredictorConfig`'s own), the
        same ones ``predict.py`` and the evaluation planner use.

        Args:
            path: the Lightning ``.ckpt`` file.
            gripper: the gripper; default the training run's (when recorded) or the paper's.
            config: the predictor config; by default ``PredictorConfig.preset(preset)`` with
                the training run's preprocessing and, for ``"default"``, the checkpoint's
                category threshold (when recorded; else 0.5).
            preset: ``"default"`` or ``"paper"`` (the paper's post-processing, threshold
                0.573), when ``config`` is not given.
            net_config: a GraspNetConfig (or dict) to use instead of the recorded one.
            trusted: allow a full unpickle when weights_only loading refuses the file.
            **overrides: PredictorConfig fields to replace, e.g. ``category_threshold=0.573``.

        Raises:
            CheckpointError: see :func:`graspnet2.inference.checkpoint.load_network`.
            InferenceConfigError: an unknown or invalid override.
        """
        from graspnet2.inference.checkpoint import load_network

        loaded = load_network(path, trusted=trusted, net_config=net_config)
        if config is None:
            config = PredictorConfig.preset(
                preset, preprocess=loaded.preprocess or PreprocessConfig()
            )
            if preset == "default" and loaded.category_threshold is not None:
                config = dataclasses.replace(config, category_threshold=loaded.category_threshold)
        elif loaded.preprocess is not None and _differs(loaded.preprocess, config.preprocess):
            log.warning(
                "preprocessing %s differs from the training run's %s",
                config.preprocess,
                loaded.preprocess,
            )
        if overrides:
            valid = {f.name for f in dataclasses.fields(PredictorConfig)}
            unknown = sorted(set(overrides) - valid)
            if unknown:
                raise InferenceConfigError(
                    f"unknown PredictorConfig field(s) {unknown}; valid: {sorted(valid)}"
                )
            config = dataclasses.replace(config, **overrides)
        return cls(loaded.net, config, gripper or loaded.gripper or GripperSpec())

    # ----------------------------------------------------------------- stages
    def prepare(self, points_scene: np.ndarray) -> PreparedCloud:
        """The evaluation preprocessing (centre, scale, a subset chosen by position), seeded.

        Bit-identical to ``data.transforms.preprocess(..., train=False)`` with
        ``np.random.default_rng(seed)`` (tests/unit/test_inference.py checks it), but only the
        resampled rows are scaled: ``normalize_cloud`` would scale all N points first.
        """
        pre = self.config.preprocess
        pts = np.asarray(points_scene, dtype=np.float64)
        centroid = pts.mean(axis=0) if pre.center else np.zeros(3)
        rng = np.random.default_rng(self.config.seed)
        index = stable_resample_indices(pts, pre.num_points, rng)
        points_net = ((pts[index] - centroid) / pre.scale_m).astype(np.float32)
        return PreparedCloud(points_net, index, centroid, float(pre.scale_m))

    def run_network(self, points_net: np.ndarray) -> dict[str, np.ndarray]:
        """Forward one prepared cloud (P, 3); per-point numpy outputs (P, ...), float64."""
        x = torch.from_numpy(np.ascontiguousarray(points_net, dtype=np.float32))
        x = x.unsqueeze(0).to(self.device)
        with torch.inference_mode():
            out = symmetric_output(self.net, x, self.config.symmetry_passes)
            try:
                arrays = {
                    "score": out.score,
                    "category_prob": out.category_prob,
                    "normal": out.normal,
                    "rotation": out.rotation_projected,
                    "rotation_confidence": rotation_confidence(out),
                }
                if self.config.rotation_alternatives > 1:  # off by default: no top-k per call
                    alternatives = bin_alternatives(out, self.config.rotation_alternatives)
                    if alternatives is not None:
                        arrays["alt_rotation"], arrays["alt_confidence"] = alternatives
            except AttributeError as exc:
                raise InferenceError(
                    f"the network returned {type(out).__name__}, not a GraspNetOutput: {exc}"
                ) from exc
            result = {k: v[0].detach().to("cpu", torch.float64).numpy() for k, v in arrays.items()}
        P = len(points_net)
        shapes = {
            "score": (P,),
            "category_prob": (P,),
            "normal": (P, 3),
            "rotation_confidence": (P,),
        }
        for key, shape in shapes.items():
            if result[key].shape != shape:
                raise InferenceError(
                    f"network output {key} has shape {result[key].shape}, expected {shape}"
                )
        return result

    def predict(self, points_scene: np.ndarray) -> GraspSet:
        """Grasps for a scene-frame cloud (see the module docstring).

        Args:
            points_scene: (N, 3) float metres, scene frame (z up, ground z = 0), N >= 1.

        Returns:
            The grasps in the scene frame, best first by ``rank_by`` (maybe empty).

        Raises:
            CloudError: for an unusable cloud (see :func:`check_scene_cloud`).
        """
        return self.predict_timed(points_scene)[0]

    def predict_timed(self, points_scene: np.ndarray) -> tuple[GraspSet, StageTimings]:
        """:meth:`predict` and the time spent in each stage."""
        cfg = self.config
        t0 = time.perf_counter()
        pts = check_scene_cloud(points_scene, cfg)
        workspace = find_workspace(pts, self.window_m, cfg.workspace)
        if workspace.empty:
            note = (
                f"nothing stands above the ground plane: {workspace.num_object_points} points "
                f"are {cfg.workspace.object_min_height_m}-{cfg.workspace.object_max_height_m} m "
                f"above it, {cfg.workspace.min_object_points} needed ({workspace.describe()})"
            )
            log.warning("no grasps: %s", note)
            total = 1e3 * (time.perf_counter() - t0)
            return GraspSet.empty(note=note), StageTimings(total, 0, 0, 0, total, 0, 0)
        predictions, network_ms = self._window_predictions(pts, workspace)
        edges = cfg.crop_edges
        index = self._geometry_index(pts, workspace, extend_edges=edges.enabled)
        t2 = time.perf_counter()
        plan = self._plan(pts, workspace, predictions, index)
        if not len(plan.grasps) and edges.enabled and edges.fallback_uncropped:
            # the continued edges blocked every grasp (an object cut by the crop, nothing
            # else reachable): the cloud as given may still hold one
            again = self._plan(
                pts, workspace, predictions, self._geometry_index(pts, workspace, False)
            )
            plan = again.after(plan)
        grasps, note = plan.grasps, plan.note
        t3 = time.perf_counter()
        if len(grasps) and grasps.below_threshold:
            log.warning("%s", note)
        elif not len(grasps):
            log.warning("no grasps: %s", note)
        timings = StageTimings(
            preprocess_ms=1e3 * (t2 - t0) - network_ms,
            network_ms=network_ms,
            approach_ms=1e3 * (t3 - t2) - plan.selection_ms,
            selection_ms=plan.selection_ms,
            total_ms=1e3 * (t3 - t0),
            num_candidates=int(plan.tried),
            num_grasps=len(grasps),
            rotation_ms=plan.rotation_ms,
            num_windows=len(workspace.windows),
        )
        return grasps.with_status(grasps.below_threshold, note), timings

    def _window_predictions(
        self, pts: np.ndarray, workspace: Workspace
    ) -> tuple[PointPredictions, float]:
        """The network's outputs over every window, each point's from the window it is most
        central in (``inference/workspace.py``); and the milliseconds of the forward passes.
        """
        parts, network_s = [], 0.0
        for k in range(len(workspace.windows)):
            rows = workspace.window_points(pts, k)
            if not len(rows):
                continue
            prepared = self.prepare(pts[rows])
            t = time.perf_counter()
            out = self.run_network(prepared.points_net)
            network_s += time.perf_counter() - t
            index = rows[prepared.index]
            owned = workspace.owner(pts[index]) == k
            part = PointPredictions(
                index[owned],
                out["score"][owned],
                out["category_prob"][owned],
                out["normal"][owned],
                out["rotation"][owned],
                out["rotation_confidence"][owned],
            )
            if "alt_rotation" in out:
                part = with_alternatives(
                    part, out["alt_rotation"][owned], out["alt_confidence"][owned]
                )
            parts.append(part)
        return PointPredictions.concatenate(parts), 1e3 * network_s

    def _geometry_index(
        self, pts: np.ndarray, workspace: Workspace, extend_edges: bool
    ) -> CloudIndex:
        """The index eq. 4, collisions and the width query (:meth:`_geometry_cloud`)."""
        cloud = self._geometry_cloud(pts, workspace, extend_edges=extend_edges)
        return CloudIndex(cloud, self.config.geometry_method)

    def _plan(
        self,
        pts: np.ndarray,
        workspace: Workspace,
        predictions: PointPredictions,
        index: CloudIndex,
    ) -> CandidatePlan:
        """Grasps above the threshold against ``index``, else the best below it."""
        cfg = self.config
        above = np.flatnonzero(predictions.category_prob > cfg.category_threshold)
        candidates = rank_candidates(predictions, above, cfg, pts, workspace.plane)
        built = build_grasps(candidates, pts, index, self.gripper, cfg, workspace.plane)
        grasps, note, tried = built.grasps, "", len(candidates)
        if not len(grasps):
            grasps, note, tried = self._below_threshold(pts, workspace, predictions, index, tried)
        return CandidatePlan(grasps, note, tried, built.selection_ms, built.rotation_ms)

    def _below_threshold(
        self,
        pts: np.ndarray,
        workspace: Workspace,
        predictions: PointPredictions,
        index: CloudIndex,
        tried: int,
    ) -> tuple[GraspSet, str, int]:
        """No grasp passed the threshold: the best below it, on points standing on objects."""
        cfg = self.config
        why = f"no grasp passed category_threshold = {cfg.category_threshold} (" + (
            f"{tried} points above it, none left after the depth, collision and duplicate filters)"
            if tried
            else "no point above it)"
        )
        if not cfg.below_threshold_fallback:
            note = why + "; below_threshold_fallback is off"
            return GraspSet.empty(note=note), note, tried
        height = workspace.plane.height(pts[predictions.index])
        on_object = np.flatnonzero(
            (predictions.category_prob <= cfg.category_threshold)
            & (height >= cfg.workspace.object_min_height_m)
        )
        on_object = on_object[np.argsort(-predictions.category_prob[on_object], kind="stable")]
        candidates = rank_candidates(predictions, on_object, cfg, pts, workspace.plane)
        grasps = build_grasps(candidates, pts, index, self.gripper, cfg, workspace.plane).grasps
        if len(grasps):
            note = (
                f"{why}: these {len(grasps)} grasps are the best below it (category_prob up to "
                f"{grasps.category_prob.max():.3f}), marked below_threshold"
            )
            return grasps.with_status(True, note), note, tried + len(candidates)
        note = (
            f"{why}; the {len(candidates)} best points below it on the objects gave no grasp "
            "either (every one collides with the cloud or cannot descend min_depth_m): "
            + workspace.describe()
        )
        return GraspSet.empty(note=note), note, tried + len(candidates)

    def predict_depth(
        self,
        depth: np.ndarray,
        intrinsics: CameraIntrinsics | None,
        depth_config: Any | None = None,
    ) -> tuple[GraspSet, Any]:
        """Grasps from a depth image: :func:`cloud_from_depth`, then :meth:`predict`.

        Returns:
            (grasps in the scene frame, the SceneCloud with ``T_scene_cam``); use
            ``grasps.transformed(scene.T_cam_scene, "camera")`` for the camera
            frame.
        """
        from graspnet2.inference.depth_input import DepthInputConfig, cloud_from_depth

        scene = cloud_from_depth(depth, intrinsics, depth_config or DepthInputConfig())
        return self.predict(scene.points_scene), scene

    @property
    def window_m(self) -> float:
        """Side of the network windows: ``workspace.window_m``, else the training window."""
        configured = self.config.workspace.window_m
        return float(configured if configured is not None else self.config.preprocess.window_m)

    def _geometry_cloud(
        self, pts: np.ndarray, workspace: Workspace | None = None, extend_edges: bool | None = None
    ) -> np.ndarray:
        """The observed points eq. 4, collisions and width use: those in the windows (all of
        a whole cloud), a seeded subset of ``geometry_max_points`` per window when more, with
        the surfaces at the cloud's crop edges continued past them (``extend_edges``, by
        default ``crop_edges.enabled``).
        """
        edges = self.config.crop_edges
        extend = edges.enabled if extend_edges is None else extend_edges
        # the whole cloud's bounds are its crop edges (windows and the subset have their own)
        bounds = (pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)) if extend else None
        if workspace is not None and not workspace.whole_cloud:
            # with a margin: a gripper at a window's edge reaches past it
            margin = _GEOMETRY_MARGIN_M
            inside = np.zeros(len(pts), dtype=bool)
            for window in workspace.windows:
                inside |= Window(window.centre_xy, window.half_m + margin).contains(pts)
            pts = pts[inside]
        limit = self.config.geometry_max_points
        if workspace is not None and limit is not None:
            limit *= len(workspace.windows)
        if limit is not None and len(pts) > limit:
            rng = np.random.default_rng([self.config.seed, 1])
            pts = pts[np.sort(rng.choice(len(pts), size=limit, replace=False))]
        if bounds is not None:
            pts = extend_crop_edges(pts, *bounds, edges)
        return pts


def _differs(a: PreprocessConfig, b: PreprocessConfig) -> bool:
    return (a.num_points, a.scale_m, a.center) != (b.num_points, b.scale_m, b.center)
