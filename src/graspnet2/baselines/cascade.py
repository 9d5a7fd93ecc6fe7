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


class CascadePlanner:
    """Network proposals, classifier verdicts (module docstring).

    Args:
        network: the end-to-end planner whose grasps are re-ranked.
        classifier: ``net(points (B, P, 3)) -> logits (B,)``, a PointNetGPD-style classifier.
        gripper: the gripper the classifier was trained for (its features are the points
            inside this gripper's closing region).
        features: the classifier's input settings, as in its training.
        top_k: how many of the network's first grasps are judged and returned.
        classifier_weight: the exponent of the classifier's probability in the new key (0:
            the network's order).
        batch_size: grasps per classifier call.
        name: the name in reports.
    """

    def __init__(
        self,
        network: NetworkPlanner,
        classifier: nn.Module,
        gripper: GripperSpec | None = None,
        features: PointCloudFeatureConfig | None = None,
        top_k: int = 32,
        classifier_weight: float = 1.0,
        batch_size: int = 512,
        name: str = "graspnet2_cascade",
    ) -> None:
        if top_k < 1 or classifier_weight < 0:
            raise BaselineError(
                f"CascadePlanner: top_k must be >= 1 and classifier_weight >= 0, got {top_k} "
                f"and {classifier_weight}"
            )
        self.network = network
        self.classifier = classifier.eval()
        self.gripper = gripper or GripperSpec()
        self.features = features or PointCloudFeatureConfig()
        self.top_k = int(top_k)
        self.classifier_weight = float(classifier_weight)
        self.batch_size = int(batch_size)
        self.name = name

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """The network's first ``top_k`` grasps, best first by the combined key."""
        head = self.network(observation).first(self.top_k)
        if len(head) == 0:
            return head
        rng = np.random.default_rng(observation.seed)
        index = CloudIndex(observation.points_scene)
        feats = pointnetgpd_features(index, head.poses, self.gripper, self.features, rng)
        prob = classifier_probabilities(self.classifier, [feats.points], self.batch_size)
        own = head.ordering_key()
        key = np.power(prob, self.classifier_weight) * np.maximum(own, 0.0)
        order = np.argsort(-key, kind="stable")
        return dataclasses.replace(head[order], rank_key=key[order])

    @classmethod
    def from_checkpoints(
        cls,
        checkpoint: str,
        classifier_checkpoint: str,
        trust_checkpoint: bool = False,
        predictor: dict[str, Any] | None = None,
        top_k: int = 32,
        classifier_weight: float = 1.0,
        batch_size: int = 512,
        name: str = "graspnet2_cascade",
        torch_threads: int | None = None,
    ) -> CascadePlanner:
        """The planner of a train.py network checkpoint (``checkpoint``, ``trust_checkpoint``
        and ``predictor`` as :meth:`NetworkPlanner.from_checkpoint` takes them) and a
        ``pointnetgpd`` classifier checkpoint (conf/grasp_planner/cascade.yaml).
        """
        set_torch_threads(torch_threads)
        network = NetworkPlanner.from_checkpoint(
            checkpoint, trust_checkpoint=trust_checkpoint, predictor=predictor
        )
        net, spec = load_baseline(classifier_checkpoint, "pointnetgpd")
        return cls(
            network,
            net,
            gripper=gripper_spec(spec.get("gripper")),
            features=PointCloudFeatureConfig(**spec.get("features", {})),
            top_k=top_k,
            classifier_weight=classifier_weight,
            batch_size=batch_size,
            name=name,
        )
