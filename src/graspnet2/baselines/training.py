"""Training of the sampling baselines' classifiers: the LightningModule (data: :mod:`.candidates`).

Candidates (:func:`.candidates.build_candidates`) are sampled on the observed clouds (ground
and object points, without the grasp points Algorithm 1 adds) of a dataset split with the
baseline's own sampler (GPG for PointNetGPD, antipodal top-down for GQ-CNN), optionally joined
by the view's label grasps (PointNetGPD: as they are; GQ-CNN: turned into top-down grasps at the
same point, axis and depth), and labelled with the analytic check of ``eval/judges/analytic.py``
against the object models: positive = collision-free with one object between the fingers
and Q_c > 0 (the rule RAHP scores grasps with). Per split the features and labels are cached
in one ``.npz`` (written atomically, named by a hash of every setting), so a re-run skips the
sampling and labelling. Positives are rare (a few per cent), so training draws batches with
a class-balanced ``WeightedRandomSampler`` (or weights the positives in the loss).

:class:`CandidateLitModule` owns the BCE loss, torchmetrics accuracy / precision / recall /
average precision and the optimiser (:class:`graspnet2.lit.OptimizerConfig`); its checkpoints
carry the network, gripper, sampler and feature settings under the ``baseline`` key, as plain
values, so ``PointNetGPDPlanner.from_checkpoint`` / ``GQCNNPlanner.from_checkpoint`` rebuild
the planner with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import logging
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn
from torchmetrics import MetricCollection
from torchmetrics.classification import (
    BinaryAccuracy,
    BinaryAveragePrecision,
    BinaryPrecision,
    BinaryRecall,
)

from graspnet2.baselines.candidate_data import CandidateDataModule
from graspnet2.baselines.candidates import INPUT_KEYS
from graspnet2.baselines.networks import baseline_net_kind
from graspnet2.baselines.planners import CHECKPOINT_KEY
from graspnet2.lit.config import OptimizerConfig
from graspnet2.lit.errors import LitConfigError
from graspnet2.plain import to_plain

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------- module
class CandidateLitModule(L.LightningModule):
    """Binary success classification of grasp candidates (either baseline network).

    Logs ``{stage}/loss`` (BCE from the logits) per step in training and per epoch in
    validation and test, and ``{stage}/accuracy``, ``/precision``, ``/recall`` (at
    ``threshold``) and ``/ap`` (average precision) per epoch.

    Args:
        net: a :class:`graspnet2.baselines.networks.PointNetClassifier` or :class:`GQCNN`.
        optimizer: an :class:`OptimizerConfig` or its fields as a dict (default Adam 1e-3).
        pos_weight: weight of the positives in the BCE (1 with balanced batches).
        threshold: probability above which a candidate counts as predicted positive.
    """

    def __init__(
        self,
        net: nn.Module,
        optimizer: OptimizerConfig | dict[str, Any] | None = None,
        pos_weight: float = 1.0,
        threshold: float = 0.5,
    ) -> None:
        super().__init__()
        if optimizer is None:
            optimizer = OptimizerConfig(name="adam", lr=1e-3, weight_decay=0.0)
        if isinstance(optimizer, dict):
            values: dict[str, Any] = {
                k: tuple(v) if isinstance(v, list) else v for k, v in optimizer.items()
            }
            optimizer = OptimizerConfig(**values)
        if not isinstance(optimizer, OptimizerConfig):
            raise TypeError(f"optimizer must be an OptimizerConfig, got {type(optimizer).__name__}")
        if not 0.0 < float(threshold) < 1.0:
            raise LitConfigError(f"threshold must lie in (0, 1), got {threshold}")
        if not float(pos_weight) > 0:
            raise LitConfigError(f"pos_weight must be > 0, got {pos_weight}")
        self.net = net
        self.net_kind = baseline_net_kind(net)
        self.input_keys = INPUT_KEYS[self.net_kind]
        self.optimizer_config = optimizer
        # plain values only: checkpoints load with weights_only=True
        config: Any = net.config  # a baseline network's config dataclass
        self.save_hyperparameters(
            {
                "net_kind": self.net_kind,
                "net_config": config.to_dict(),
                "optimizer": to_plain(optimizer),
                "pos_weight": float(pos_weight),
                "threshold": float(threshold),
            }
        )
        self.pos_weight: Tensor
        self.register_buffer("pos_weight", torch.tensor(float(pos_weight)), persistent=False)
        metrics = MetricCollection(
            {
                "accuracy": BinaryAccuracy(threshold=threshold),
                "precision": BinaryPrecision(threshold=threshold),
                "recall": BinaryRecall(threshold=threshold),
                "ap": BinaryAveragePrecision(),
            }
        )
        self.val_metrics = metrics.clone(prefix="val/")
        self.test_metrics = metrics.clone(prefix="test/")

    def forward(self, batch: dict[str, Tensor]) -> Tensor:
        """Logits (B,) of a candidate batch."""
        return self.net(*(batch[k] for k in self.input_keys))

    def _loss(self, logits: Tensor, label: Tensor) -> Tensor:
        return nn.functional.binary_cross_entropy_with_logits(
            logits, label, pos_weight=self.pos_weight
        )

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        """Weighted binary cross-entropy of a batch, logged per step."""
        logits = self(batch)
        loss = self._loss(logits, batch["label"])
        self.log(
            "train/loss", loss, on_step=True, on_epoch=False, prog_bar=True, batch_size=len(logits)
        )
        return loss

    def _eval(self, stage: str, metrics: MetricCollection, batch: dict[str, Tensor]) -> None:
        logits = self(batch)
        loss = self._loss(logits, batch["label"])
        self.log(
            f"{stage}/loss",
            loss,
            on_step=False,
            on_epoch=True,
            prog_bar=True,
            batch_size=len(logits),
        )
        metrics.update(torch.sigmoid(logits), batch["label"].long())
        self.log_dict(metrics, on_step=False, on_epoch=True, batch_size=len(logits))

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        """Log the loss and the classification metrics of a validation batch, per epoch."""
        self._eval("val", self.val_metrics, batch)

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        """Log the loss and the classification metrics of a test batch, per epoch."""
        self._eval("test", self.test_metrics, batch)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        """The optimiser that ``optimizer_config`` builds over all parameters."""
        return self.optimizer_config.build(self.parameters())

    def baseline_spec(self) -> dict[str, Any]:
        """The checkpoint's ``baseline`` entry: network, and the datamodule's settings."""
        config: Any = self.net.config  # a baseline network's config dataclass
        spec: dict[str, Any] = {
            "net_kind": self.net_kind,
            "net_config": config.to_dict(),
        }
        dm = getattr(self._trainer, "datamodule", None) if self._trainer is not None else None
        if isinstance(dm, CandidateDataModule):
            spec.update(dm.spec())
        return spec

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Store :meth:`baseline_spec`, so that planners load without the datamodule."""
        checkpoint[CHECKPOINT_KEY] = self.baseline_spec()
