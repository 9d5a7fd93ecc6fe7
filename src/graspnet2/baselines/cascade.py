"""The network's grasps re-ranked by a local grasp classifier: a two-stage planner.

The end-to-end network proposes grasps in one pass over the cloud; a PointNet classifier of the
PointNetGPD kind (``baselines/networks.py``) judges one grasp at a time from the points in and
around its closing region, a view the per-point heads never take. The shipped one was trained
on the network's own proposals (``+experiment=cascade_classifier``); its checkpoint carries the
region it reads (``PointCloudFeatureConfig.context_m``). Executed in the simulator, a quarter of the
network's first 5 grasps are ones the labels' check rejects (docs/model_card.md, "What its
first 5 grasps do in the simulator"): this planner asks the classifier about the network's
first ``top_k`` and orders them by ``P_classifier ** classifier_weight x`` the network's own
key (``GraspSet.ordering_key``: its rank_key, else its score). The grasps after the first
``top_k`` are dropped: a robot executes the first, RAHP's sweep sees ``top_k`` per view.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import PointCloudFeatureConfig, pointnetgpd_features
from graspnet2.baselines.planners import classifier_probabilities, gripper_spec, load_baseline
from graspnet2.eval.grasp_planner import NetworkPlanner, PlannerInput, set_torch_threads
from graspnet2.geometry.approach import CloudIndex
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.validation import checked, frozen_config


@frozen_config(BaselineError, coerce=True)
class RerankConfig:
    """The classifier stage's settings (conf/rerank/cascade.yaml, shared by
    ``grasp_planner=cascade`` and ``predict.py``).

    Attributes:
        classifier_checkpoint: a ``pointnetgpd`` classifier checkpoint (train.py
            ``+experiment=cascade_classifier``, then scripts/export_baseline.py); None where
            the classifier is given as a module (``GraspReranker(net, config=...)``).
        top_k: how many of the set's first grasps are judged and returned.
        classifier_weight: the exponent of the classifier's probability in the new key (0:
            the set's own order).
        batch_size: grasps per classifier call.
    """

    classifier_checkpoint: Path | None = None
    top_k: int = checked(32, ge=1)
    # 16, nearly the classifier alone, ties with 8 on validation views (docs/baselines.md)
    classifier_weight: float = checked(16.0, ge=0)
    batch_size: int = checked(512, ge=1)


class GraspReranker:
    """The classifier stage alone: re-orders a grasp set's first ``top_k`` grasps.

    Their new key is ``P_classifier ** classifier_weight x`` their own (module docstring). The
    cascade planner applies it to the network's grasps, and ``predict.py`` to the API's
    (``rerank`` in conf/predict.yaml)::

        grasps = GraspPredictor.from_checkpoint(network_ckpt).predict(points_scene)
        reranker = GraspReranker.from_config(RerankConfig(classifier_checkpoint=ckpt))
        grasps = reranker(grasps, points_scene)

    Args:
        classifier: ``net(points (B, P, 3)) -> logits (B,)``, a PointNetGPD-style classifier.
        gripper: the gripper the classifier was trained for (its features are the points
            inside and around this gripper's closing region).
        features: the classifier's input settings, as in its training.
        config: ``top_k``, ``classifier_weight`` and ``batch_size`` (its checkpoint path is
            not read here: :meth:`from_config` loads it).
    """

    def __init__(
        self,
        classifier: nn.Module,
        gripper: GripperSpec | None = None,
        features: PointCloudFeatureConfig | None = None,
        config: RerankConfig | None = None,
    ) -> None:
        self.classifier = classifier.eval()
        self.gripper = gripper or GripperSpec()
        self.features = features or PointCloudFeatureConfig()
        self.config = config or RerankConfig()

    @property
    def top_k(self) -> int:
        """How many of the set's first grasps are judged and returned."""
        return self.config.top_k

    @property
    def classifier_weight(self) -> float:
        """The exponent of the classifier's probability in the new key."""
        return self.config.classifier_weight

    def __call__(
        self,
        grasps: GraspSet,
        points_scene: np.ndarray,
        seed: int = 0,
    ) -> GraspSet:
        """The first ``top_k`` of ``grasps`` (in their order), best first by the combined key
        (their new ``rank_key``).

        Args:
            grasps: grasps in the scene frame, in their planner's order.
            points_scene: (N, 3) the cloud they were planned on, metres, scene frame.
            seed: seeds the classifier's point subsampling.

        Raises:
            BaselineError: ``points_scene`` is not an (N, 3) cloud or the grasps are not in
                the scene frame.
        """
        points = np.asarray(points_scene, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
            raise BaselineError(
                f"GraspReranker: points_scene must be a finite (N, 3) cloud, got shape "
                f"{points.shape}"
            )
        if grasps.frame != "scene":
            raise BaselineError(
                f"GraspReranker: grasps must be in the scene frame, not {grasps.frame!r}"
            )
        head = grasps.first(self.top_k)
        if len(head) == 0:
            return head
        rng = np.random.default_rng(seed)
        index = CloudIndex(points)
        feats = pointnetgpd_features(index, head.poses, self.gripper, self.features, rng)
        prob = classifier_probabilities(self.classifier, [feats.points], self.config.batch_size)
        own = head.ordering_key()
        key = np.power(prob, self.classifier_weight) * np.maximum(own, 0.0)
        order = np.argsort(-key, kind="stable")
        return dataclasses.replace(head[order], rank_key=key[order])

    @classmethod
    def from_config(cls, config: RerankConfig) -> GraspReranker:
        """The reranker of ``config``'s classifier checkpoint, with the gripper and features it
        was trained with (``models/baselines/cascade_classifier.ckpt``).
        """
        if config.classifier_checkpoint is None:
            raise BaselineError(
                "RerankConfig.classifier_checkpoint is missing: the classifier stage needs a "
                "checkpoint (conf/rerank/cascade.yaml names the shipped one)"
            )
        net, spec = load_baseline(config.classifier_checkpoint, "pointnetgpd")
        return cls(
            net,
            gripper=gripper_spec(spec.get("gripper")),
            features=PointCloudFeatureConfig(**spec.get("features", {})),
            config=config,
        )


class CascadePlanner:
    """Network proposals, classifier verdicts (module docstring).

    Args:
        network: the end-to-end planner whose grasps are re-ranked.
        reranker: the classifier stage.
        name: the name in reports.
    """

    def __init__(
        self, network: NetworkPlanner, reranker: GraspReranker, name: str = "graspnet2_cascade"
    ) -> None:
        planned_for = network.predictor.gripper
        if planned_for != reranker.gripper:  # it would read the points between other fingers
            raise BaselineError(
                f"CascadePlanner: the classifier was trained for the gripper "
                f"{reranker.gripper.to_dict()}, the network plans for {planned_for.to_dict()}"
            )
        self.network = network
        self.reranker = reranker
        self.name = name

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """The network's first ``top_k`` grasps, best first by the combined key."""
        grasps = self.network(observation)
        return self.reranker(grasps, observation.points_scene, observation.seed)

    @classmethod
    def from_checkpoints(
        cls,
        checkpoint: str,
        rerank: RerankConfig,
        trust_checkpoint: bool = False,
        predictor: dict[str, Any] | None = None,
        name: str = "graspnet2_cascade",
        torch_threads: int | None = None,
    ) -> CascadePlanner:
        """The planner of a train.py network checkpoint (``checkpoint``, ``trust_checkpoint``
        and ``predictor`` as :meth:`NetworkPlanner.from_checkpoint` takes them) and the
        classifier stage of ``rerank`` (conf/grasp_planner/cascade.yaml).
        """
        if isinstance(rerank, dict):  # a plain node (instantiate_node converts typed ones)
            rerank = RerankConfig(**rerank)
        if rerank.classifier_checkpoint is None:
            raise BaselineError(
                "grasp_planner=cascade needs a classifier stage (rerank.classifier_checkpoint, "
                "conf/rerank/cascade.yaml); for the network alone use grasp_planner=network"
            )
        set_torch_threads(torch_threads)
        network = NetworkPlanner.from_checkpoint(
            checkpoint, trust_checkpoint=trust_checkpoint, predictor=predictor
        )
        return cls(network, GraspReranker.from_config(rerank), name=name)
