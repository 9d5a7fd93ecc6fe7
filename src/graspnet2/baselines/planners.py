"""The sampling baselines as planners of the one interface (``eval/grasp_planner.py``).

* :class:`PointNetGPDPlanner`: GPG candidates on the cloud (:func:`sample_gpg`), each scored by
  the PointNet classifier on its closing-region points.
* :class:`GQCNNPlanner`: antipodal top-down candidates on the depth map rendered from the cloud
  (:func:`sample_antipodal`), scored by the GQ-CNN on depth crops, refined by the
  cross-entropy method as in the paper (VI.A): ``iterations`` = 3 rounds of keeping the best
  ``elite_fraction`` of the samples, fitting a Gaussian mixture with ``num_samples // 5``
  components to them (:func:`fit_gmm`, a small weighted EM with diagonal covariances in numpy)
  and sampling ``num_samples`` new grasps from it. The search space of a top-down grasp is
  [centre x, centre y, cos 2 phi, sin 2 phi, depth offset] (2 phi: the opening axis is
  defined modulo pi).

Both return a :class:`GraspSet` sorted best first with score = category_prob = the classifier's
success probability, depth d capped by eq. 4 (``geometry/approach.py``) and the width measured
on the cloud. Randomness comes from ``PlannerInput.seed`` only. Build them from a training
checkpoint with ``from_checkpoint`` (``torch.load(weights_only=True)``; the checkpoint carries
the network, gripper, sampler and feature settings it was trained with).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from graspnet2.baselines.antipodal import AntipodalConfig, sample_antipodal, topdown_grasps
from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import (
    DepthCropConfig,
    PointCloudFeatureConfig,
    gqcnn_features,
    pointnetgpd_features,
    render_topdown,
)
from graspnet2.baselines.gpg import GPGConfig, sample_gpg
from graspnet2.baselines.networks import build_baseline_net
from graspnet2.baselines.sampling import Candidates
from graspnet2.eval.grasp_planner import PlannerInput, set_torch_threads
from graspnet2.geometry.approach import CloudIndex
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)

#: checkpoint key holding the baseline's settings (plain dicts, readable with weights_only).
CHECKPOINT_KEY = "baseline"


# ------------------------------------------------------------------------------- scoring
def classifier_probabilities(
    net: nn.Module, inputs: list[np.ndarray], batch_size: int
) -> np.ndarray:
    """Sigmoid of the logits of ``net(*inputs)`` in batches, no gradients, (K,) float64."""
    K = len(inputs[0])
    out = np.zeros(K)
    if K == 0:
        return out
    net.eval()
    with torch.inference_mode():
        for s in range(0, K, batch_size):
            batch = [torch.from_numpy(np.ascontiguousarray(x[s : s + batch_size])) for x in inputs]
            out[s : s + batch_size] = torch.sigmoid(net(*batch)).double().numpy()
    return out


# ----------------------------------------------------------------------------- GMM / CEM
@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """Diagonal-covariance Gaussian mixture. weights (K,), means (K, D), stds (K, D)."""

    weights: np.ndarray
    means: np.ndarray
    stds: np.ndarray

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, D) samples."""
        k = rng.choice(len(self.weights), size=n, p=self.weights)
        return self.means[k] + self.stds[k] * rng.standard_normal((n, self.means.shape[1]))


def fit_gmm(
    x: np.ndarray,
    num_components: int,
    rng: np.random.Generator,
    min_std: np.ndarray,
    sample_weights: np.ndarray | None = None,
    iterations: int = 10,
) -> GaussianMixture:
    """Weighted EM for a diagonal Gaussian mixture, initialised at random data points.

    Args:
        x: (N, D) data.
        num_components: K (clipped to N).
        rng: picks the initial means.
        min_std: (D,) floor of every standard deviation (the regularisation; also the spread
            of a component holding a single point).
        sample_weights: (N,) non-negative weights (default uniform).
        iterations: EM iterations.
    """
    x = np.asarray(x, dtype=np.float64)
    N, D = x.shape
    K = int(max(1, min(num_components, N)))
    w = np.ones(N) if sample_weights is None else np.maximum(np.asarray(sample_weights, float), 0)
    if w.sum() <= 0:
        w = np.ones(N)
    w = w / w.sum()
    floor = np.broadcast_to(np.asarray(min_std, dtype=np.float64), (D,))
    means = x[rng.choice(N, K, replace=False)]
    stds = np.tile(np.maximum(x.std(axis=0), floor), (K, 1))
    mix = np.full(K, 1.0 / K)
    for _ in range(iterations):
        z = (x[:, None, :] - means[None]) / stds[None]
        logp = np.log(mix)[None] - 0.5 * np.sum(z * z, axis=2) - np.sum(np.log(stds), axis=1)[None]
        logp -= logp.max(axis=1, keepdims=True)
        resp = np.exp(logp)
        resp /= resp.sum(axis=1, keepdims=True)
        resp *= w[:, None]
        nk = resp.sum(axis=0) + 1e-12
        means = (resp.T @ x) / nk[:, None]
        var = (resp.T @ (x * x)) / nk[:, None] - means**2
        stds = np.sqrt(np.maximum(var, floor**2))
        mix = nk / nk.sum()
    return GaussianMixture(mix, means, stds)


@frozen_config(BaselineError, prefix="CEMConfig.", coerce=True)
class CEMConfig:
    """The cross-entropy refinement of :class:`GQCNNPlanner` (paper VI.A, Dex-Net 2.0).

    Attributes:
        iterations: refits (paper: 3).
        elite_fraction: share of the samples, best first, a refit keeps (Dex-Net: 0.25).
        component_divisor: the mixture has num_samples // this components (paper: 5), at most
            one per elite sample.
        min_std: floor of the mixture's standard deviations per search dimension [x m, y m,
            cos 2phi, sin 2phi, depth m].
        return_all: return the grasps of every iteration, not only the last.
    """

    iterations: int = checked(3, ge=0)
    elite_fraction: float = checked(0.25, gt=0, le=1)
    component_divisor: int = checked(5, ge=1)
    min_std: tuple[float, float, float, float, float] = checked(
        (0.002, 0.002, 0.05, 0.05, 0.002), gt=0
    )
    return_all: bool = False


def cem_refit(
    x: np.ndarray,
    scores: np.ndarray,
    num_samples: int,
    config: CEMConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """One cross-entropy step: fit a mixture to the elite of ``x`` (N, D) by ``scores`` (N,)
    and draw ``num_samples`` new points from it.

    Returns:
        (num_samples, D); (0, D) when ``x`` is empty.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return np.zeros((0, x.shape[1] if x.ndim == 2 else 5))
    n_elite = max(1, int(math.ceil(config.elite_fraction * len(x))))
    elite = x[np.argsort(-np.asarray(scores), kind="stable")[:n_elite]]
    K = max(1, min(num_samples // config.component_divisor, n_elite))
    gmm = fit_gmm(elite, K, rng, np.asarray(config.min_std[: x.shape[1]]))
    return gmm.sample(num_samples, rng)


def cross_entropy_search(
    x0: np.ndarray,
    score_fn: Any,
    num_samples: int,
    config: CEMConfig,
    rng: np.random.Generator,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Score ``x0``, then ``config.iterations`` rounds of :func:`cem_refit` and scoring.

    Args:
        x0: (N, D) initial samples.
        score_fn: ``score_fn(x (M, D)) -> (x_kept (M', D), scores (M',))``: it may drop
            invalid samples.
        num_samples: samples per refit.
        config: the CEM settings.
        rng: the generator.

    Returns:
        [(x, scores)] of every round, the initial one first.
    """
    rounds = [score_fn(x0)]
    for _ in range(config.iterations):
        x, s = rounds[-1]
        if len(x) == 0:
            break
        rounds.append(score_fn(cem_refit(x, s, num_samples, config, rng)))
    return rounds


# ------------------------------------------------------------------------------ planners
def gripper_spec(value: GripperSpec | dict | None) -> GripperSpec:
    """The gripper of a checkpoint's spec (its plain dict), a given spec, or the default."""
    if value is None:
        return GripperSpec()
    return value if isinstance(value, GripperSpec) else GripperSpec.from_plain(dict(value))


class _SamplingPlanner:
    """What both sampling planners share: the gripper, the sampler with its candidate count,
    the classifier's input settings, the network batch and the report name.
    """

    def __init__(
        self,
        gripper: GripperSpec | dict | None,
        sampler: Any,
        features: Any,
        num_samples: int | None,
        batch_size: int,
        name: str,
    ) -> None:
        self.gripper = gripper_spec(gripper)
        if num_samples is not None:
            sampler = dataclasses.replace(sampler, num_samples=int(num_samples))
        self.sampler = sampler
        self.features = features
        self.batch_size = int(batch_size)
        self.name = name

    @property
    def num_samples(self) -> int:
        return self.sampler.num_samples


class PointNetGPDPlanner(_SamplingPlanner):
    """GPG sampling + PointNet scoring (module docstring).

    Args:
        classifier: ``net(points (B, P, 3)) -> logits (B,)`` (:class:`PointNetClassifier`).
        gripper: the gripper the classifier was trained for.
        sampler: GPG settings; ``num_samples`` below overrides its count.
        features: the classifier's input settings (as in training).
        num_samples: candidates per call (None: ``sampler.num_samples``).
        batch_size: candidates per network call.
        name: the name in reports.
    """

    def __init__(
        self,
        classifier: nn.Module,
        gripper: GripperSpec | None = None,
        sampler: GPGConfig | None = None,
        features: PointCloudFeatureConfig | None = None,
        num_samples: int | None = None,
        batch_size: int = 512,
        name: str = "pointnetgpd",
    ) -> None:
        super().__init__(
            gripper,
            sampler or GPGConfig(),
            features or PointCloudFeatureConfig(),
            num_samples,
            batch_size,
            name,
        )
        self.classifier = classifier.eval()

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """GPG candidates on the observed cloud, scored by the classifier's probability."""
        rng = np.random.default_rng(observation.seed)
        pts = observation.points_scene
        if len(pts) == 0:
            return GraspSet.empty()
        index = CloudIndex(pts)
        cands = sample_gpg(pts, self.gripper, self.sampler, rng, observation.T_scene_cam, index)
        if len(cands) == 0:
            return GraspSet.empty()
        feats = pointnetgpd_features(index, cands.poses(), self.gripper, self.features, rng)
        prob = classifier_probabilities(self.classifier, [feats.points], self.batch_size)
        return cands.to_grasp_set(prob)

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str | Path,
        num_samples: int | None = None,
        batch_size: int = 512,
        name: str = "pointnetgpd",
        torch_threads: int | None = None,
    ) -> PointNetGPDPlanner:
        """The planner of a ``pointnetgpd`` training checkpoint (see :func:`load_baseline`;
        conf/grasp_planner/pointnetgpd.yaml); ``torch_threads``: this process's torch threads.
        """
        set_torch_threads(torch_threads)
        net, spec = load_baseline(checkpoint, "pointnetgpd")
        return cls(
            net,
            gripper=gripper_spec(spec.get("gripper")),
            sampler=GPGConfig(**spec.get("sampler", {})),
            features=PointCloudFeatureConfig(**spec.get("features", {})),
            num_samples=num_samples,
            batch_size=batch_size,
            name=name,
        )


class GQCNNPlanner(_SamplingPlanner):
    """Antipodal sampling + GQ-CNN scoring + cross-entropy refinement (module docstring).

    Args:
        cnn: ``net(image (B, 1, S, S), gripper_depth (B, 1)) -> logits (B,)`` (:class:`GQCNN`).
        gripper: the gripper the network was trained for.
        sampler: antipodal sampler settings; ``num_samples`` below overrides its count.
        features: the depth-crop settings (as in training).
        num_samples: grasps per CEM round (None: ``sampler.num_samples``).
        cem: the refinement (paper: 3 iterations, num_samples // 5 components).
        batch_size: grasps per network call.
        name: the name in reports.
    """

    def __init__(
        self,
        cnn: nn.Module,
        gripper: GripperSpec | None = None,
        sampler: AntipodalConfig | None = None,
        features: DepthCropConfig | None = None,
        num_samples: int | None = None,
        cem: CEMConfig | None = None,
        batch_size: int = 512,
        name: str = "gqcnn",
    ) -> None:
        super().__init__(
            gripper,
            sampler or AntipodalConfig(),
            features or DepthCropConfig(),
            num_samples,
            batch_size,
            name,
        )
        self.cnn = cnn.eval()
        self.cem = cem or CEMConfig()

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """Antipodal candidates on the top-down depth map, refined by CEM on the CNN's score."""
        rng = np.random.default_rng(observation.seed)
        pts = observation.points_scene
        if len(pts) == 0:
            return GraspSet.empty()
        image = render_topdown(pts, self.features.topdown)
        index = CloudIndex(pts)
        cands, params = sample_antipodal(pts, self.gripper, self.sampler, rng, image, index)
        if len(cands) == 0:
            return GraspSet.empty()
        lo, hi = self.sampler.depth_offset_range_m
        found: list[Candidates] = []
        probs: list[np.ndarray] = []

        def score(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            phi = 0.5 * np.arctan2(x[:, 3], x[:, 2])
            offset = np.clip(x[:, 4], lo, hi)
            c, valid = topdown_grasps(
                x[:, :2], phi, offset, image, index, self.gripper, self.sampler
            )
            c = c[valid]
            feats = gqcnn_features(image, c.grasps, self.features)
            p = classifier_probabilities(
                self.cnn, [feats.image, feats.gripper_depth], self.batch_size
            )
            found.append(c)
            probs.append(p)
            return x[valid], p

        x0 = np.stack(
            [
                params[:, 0],
                params[:, 1],
                np.cos(2 * params[:, 2]),
                np.sin(2 * params[:, 2]),
                params[:, 3],
            ],
            axis=1,
        )
        cross_entropy_search(x0, score, self.num_samples, self.cem, rng)
        if self.cem.return_all:
            return Candidates.concatenate(found).to_grasp_set(np.concatenate(probs))
        last = max(i for i, c in enumerate(found) if len(c) or i == 0)
        return found[last].to_grasp_set(probs[last])

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str | Path,
        num_samples: int | None = None,
        cem: CEMConfig | None = None,
        batch_size: int = 512,
        name: str = "gqcnn",
        torch_threads: int | None = None,
    ) -> GQCNNPlanner:
        """The planner of a ``gqcnn`` training checkpoint (see :func:`load_baseline`;
        conf/grasp_planner/gqcnn.yaml); ``torch_threads``: this process's torch threads.
        """
        set_torch_threads(torch_threads)
        net, spec = load_baseline(checkpoint, "gqcnn")
        return cls(
            net,
            gripper=gripper_spec(spec.get("gripper")),
            sampler=AntipodalConfig(**spec.get("sampler", {})),
            features=DepthCropConfig(**spec.get("features", {})),
            num_samples=num_samples,
            cem=cem,
            batch_size=batch_size,
            name=name,
        )


def load_baseline(path: str | Path, kind: str | None = None) -> tuple[nn.Module, dict[str, Any]]:
    """The network (eval mode, CPU) and settings of a baseline checkpoint.

    A checkpoint is a Lightning ``.ckpt`` of
    :class:`graspnet2.baselines.training.CandidateLitModule` (``state_dict`` with ``net.``
    prefixes) or any file holding ``state_dict`` and the :data:`CHECKPOINT_KEY` dict
    ``{net_kind, net_config, gripper, sampler, features}``. It is read with
    ``torch.load(weights_only=True)``: plain tensors and containers only.

    Raises:
        BaselineError: a missing or foreign file, or a checkpoint of another kind.
    """
    path = Path(path)
    if path.is_dir():
        raise BaselineError(f"baseline checkpoint {path} is a folder, not a checkpoint file")
    if not path.is_file() and kind is not None:
        raise BaselineError(
            f"no {kind} checkpoint at {path}; train one with "
            f"`python train.py +experiment=baseline_{kind}` (docs/baselines.md)"
        )
    if not path.is_file():
        raise BaselineError(f"baseline checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (unpickling errors have many types)
        raise BaselineError(f"cannot read baseline checkpoint {path}: {exc}") from exc
    spec = ckpt.get(CHECKPOINT_KEY) if isinstance(ckpt, dict) else None
    hparams: Any = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    if (not isinstance(spec, dict)) and hasattr(hparams, "get") and hparams.get("net_config"):
        raise BaselineError(
            f"{path} is a graspnet2 network checkpoint, not a baseline's: evaluate it with "
            f"grasp_planner=network grasp_planner.checkpoint={path}, or predict with "
            f"python predict.py checkpoint={path}"
        )
    if not isinstance(spec, dict) or "net_kind" not in spec:
        raise BaselineError(
            f"{path} is not a baseline checkpoint (no '{CHECKPOINT_KEY}' entry): train one with "
            "`python train.py +experiment=baseline_pointnetgpd` (or baseline_gqcnn)"
        )
    if kind is not None and spec["net_kind"] != kind:
        raise BaselineError(f"{path} holds a {spec['net_kind']} network, not {kind}")
    net = build_baseline_net(spec["net_kind"], spec.get("net_config"))
    state = {
        k.removeprefix("net."): v for k, v in ckpt["state_dict"].items() if k.startswith("net.")
    }
    try:
        net.load_state_dict(state or ckpt["state_dict"])
    except RuntimeError as exc:
        raise BaselineError(
            f"{path}: weights do not fit the {spec['net_kind']} network: {exc}"
        ) from exc
    return net.eval(), spec


def planner_from_checkpoint(path: str | Path, **kwargs: Any) -> PointNetGPDPlanner | GQCNNPlanner:
    """Either baseline, chosen by the checkpoint's ``net_kind``."""
    _, spec = load_baseline(path)
    cls = PointNetGPDPlanner if spec["net_kind"] == "pointnetgpd" else GQCNNPlanner
    return cls.from_checkpoint(path, **kwargs)
