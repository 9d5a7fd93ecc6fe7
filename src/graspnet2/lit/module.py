"""The LightningModule that trains a grasp network: it owns the loss, the metrics and the optimiser.

The network is any plain ``nn.Module`` mapping points (B, N, 3) to a
``graspnet2.nn.GraspNetOutput``; it is passed in, not built here (the Lightning+Hydra template's
``MNISTLitModule`` pattern). Batches are ``graspnet2.data.datamodule.SceneBatch``: labels and
masks come from the data, never from the network, and Lightning moves batches to the device.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import lightning as L
import torch
from torch import Tensor, nn

from graspnet2.lit.config import DistillConfig, OptimizerConfig, SchedulerConfig
from graspnet2.lit.distill import distill_term, freeze
from graspnet2.lit.errors import LitConfigError
from graspnet2.lit.metrics import GraspMetrics
from graspnet2.losses import LossConfig, LossWeights, MultiMaskLoss, MultiMaskLossFn
from graspnet2.plain import to_plain

if TYPE_CHECKING:
    from graspnet2.data.datamodule import SceneBatch
    from graspnet2.nn import GraspNetOutput

log = logging.getLogger(__name__)

# The configs are saved as hyperparameters in checkpoints; let torch.load(weights_only=True),
# which load_from_checkpoint uses by default, rebuild them.
torch.serialization.add_safe_globals(
    [LossConfig, LossWeights, OptimizerConfig, SchedulerConfig, DistillConfig]
)


class GraspLitModule(L.LightningModule):
    """Training, validation, test and prediction steps of a grasp network.

    Logs every loss term (``{stage}/loss`` = the weighted total, ``{stage}/loss_score``,
    ``/loss_category``, ``/loss_normal``, ``/loss_rotation``): per step in training, per epoch
    in validation and test. Validation and test also log the masked :class:`GraspMetrics`
    (``{stage}/category_accuracy``, ``/category_precision``, ``/category_recall``,
    ``/normal_angle_deg``, ``/rotation_angle_deg``, ``/score_mae``).

    Args:
        net: the network: ``net(points (B, N, 3)) -> GraspNetOutput``.
        loss: the multi-mask loss options (default :class:`LossConfig`).
        optimizer: the optimiser (default: the paper's SGD, :class:`OptimizerConfig`).
        scheduler: an optional learning-rate schedule (default none: a fixed rate, as in the
            paper).
        category_threshold: category probability in (0, 1) above which the metrics count a
            point as a grasp point.
        distill: the self-distillation term (default off, :class:`DistillConfig`); with a
            weight, :meth:`attach_teacher` must give it its teacher before training
            (train.py does, from ``teacher_checkpoint``).

    Raises:
        LitConfigError: for a threshold outside (0, 1).
    """

    def __init__(
        self,
        net: nn.Module,
        loss: LossConfig | None = None,
        optimizer: OptimizerConfig | None = None,
        scheduler: SchedulerConfig | None = None,
        category_threshold: float = 0.5,
        net_config: dict | None = None,
        distill: DistillConfig | None = None,
    ) -> None:
        super().__init__()
        loss = loss if loss is not None else LossConfig()
        optimizer = optimizer if optimizer is not None else OptimizerConfig()
        for name, value, cls in (
            ("loss", loss, LossConfig),
            ("optimizer", optimizer, OptimizerConfig),
            ("scheduler", scheduler, (SchedulerConfig, type(None))),
            ("distill", distill, (DistillConfig, type(None))),
        ):
            if not isinstance(value, cls):
                raise TypeError(f"{name} must be a {cls}, got {type(value).__name__}")
        if distill is not None and distill.weight == 0:
            # off: saved as None, so that a checkpoint names no class an older install lacks
            distill = None
        if not 0.0 < float(category_threshold) < 1.0:
            raise LitConfigError(f"category_threshold must lie in (0, 1), got {category_threshold}")
        # The resolved configs, not the arguments, so that a checkpoint keeps its settings when
        # the defaults change. The net is in the state dict: load_from_checkpoint(path, net=...).
        # Loggers get plain dicts (:meth:`setup`): Lightning's hparams writers refuse frozen
        # dataclasses.
        self.save_hyperparameters(
            {
                "loss": loss,
                "optimizer": optimizer,
                "scheduler": scheduler,
                "category_threshold": float(category_threshold),
                # plain dict of the network's structure (conf/model/*.yaml), so a checkpoint
                # alone rebuilds its network (graspnet2.inference.GraspPredictor.from_checkpoint)
                "net_config": net_config,
                "distill": distill,
            },
            logger=False,
        )
        self._hparams_logged = False
        self.net = net
        self.loss_fn = MultiMaskLossFn(loss)
        self.val_metrics = GraspMetrics(threshold=category_threshold)
        self.test_metrics = GraspMetrics(threshold=category_threshold)
        self._teacher: list[nn.Module] = []  # a list: not a submodule (state dict, optimiser)

    def attach_teacher(self, teacher: nn.Module) -> None:
        """The frozen network whose symmetry-averaged answer the distillation term targets
        (:class:`DistillConfig`); kept out of the state dict, the optimiser and ``train()``.
        """
        self._teacher[:] = [freeze(teacher)]

    def setup(self, stage: str) -> None:
        """Send the hyperparameters to the Trainer's loggers once, as plain values."""
        if self._hparams_logged or self._trainer is None:
            return
        for logger in self.loggers:
            logger.log_hyperparams(plain_hparams(self.hparams))
        self._hparams_logged = True

    # ------------------------------------------------------------------------------ forward
    def forward(self, points: Tensor) -> GraspNetOutput:
        """The network output for points (B, N, 3) in the normalised frame."""
        return self.net(points)

    def model_step(self, batch: SceneBatch) -> tuple[GraspNetOutput, MultiMaskLoss]:
        """The output and the loss of one batch."""
        output = self._net_on(batch)
        bins = getattr(batch, "rotation_bins", None)
        return output, self.loss_fn(output, batch.labels, batch.masks, bins)

    def _net_on(self, batch: SceneBatch) -> GraspNetOutput:
        # Batches from a DataModule with the network's neighbourhood plan carry the indices the
        # network would otherwise compute itself (same values, computed in the workers).
        hood = getattr(batch, "neighbourhoods", None)
        if hood is None:
            return self.net(batch.points)
        return self.net(batch.points, neighbourhoods=hood)

    # -------------------------------------------------------------------------------- steps
    def training_step(self, batch: SceneBatch, batch_idx: int) -> Tensor:
        """The total multi-mask loss of a batch, plus ``lit.distill``'s weighted term when it is
        on; the terms are logged per step (``train/loss`` is the multi-mask total, without the
        distillation, ``train/loss_distill`` the unweighted distillation term).
        """
        output, loss = self.model_step(batch)
        self._log_loss("train", loss, batch.batch_size, on_step=True, on_epoch=False)
        distill: DistillConfig | None = self.hparams.get("distill")  # None when off
        if distill is None:
            return loss.total
        if not self._teacher:
            raise LitConfigError(
                "distill.weight > 0 but no teacher is attached: call attach_teacher(net) "
                "(train.py loads distill.teacher_checkpoint)"
            )
        teacher = self._teacher[0].to(self.device)
        hood = getattr(batch, "neighbourhoods", None)
        term = distill_term(output, teacher, batch.points, batch.masks, distill, hood)
        self.log("train/loss_distill", term.detach(), on_step=True, batch_size=batch.batch_size)
        return loss.total + distill.weight * term

    def validation_step(self, batch: SceneBatch, batch_idx: int) -> None:
        """Log the validation loss terms and grasp metrics of a batch, as epoch means."""
        self._eval_step("val", self.val_metrics, batch)

    def test_step(self, batch: SceneBatch, batch_idx: int) -> None:
        """Log the test loss terms and grasp metrics of a batch, as epoch means."""
        self._eval_step("test", self.test_metrics, batch)

    def predict_step(
        self, batch: SceneBatch | Tensor, batch_idx: int, dataloader_idx: int = 0
    ) -> GraspNetOutput:
        """The network output for a SceneBatch or a points tensor (B, N, 3)."""
        if isinstance(batch, Tensor):
            return self.net(batch)
        return self._net_on(batch)

    def _eval_step(self, stage: str, metrics: GraspMetrics, batch: SceneBatch) -> None:
        output, loss = self.model_step(batch)
        self._log_loss(stage, loss, batch.batch_size, on_step=False, on_epoch=True)
        metrics.update(
            output,
            batch.labels,
            batch.masks,
            getattr(batch, "rotation_bins", None),
            getattr(batch, "num_rotation_bins", None),
        )
        with_bins = getattr(batch, "rotation_bins", None) is not None
        for name, metric in metrics.items():
            if name == "rotation_valid" and not with_bins:
                continue  # no rotation-bin targets in these batches: nothing to measure
            self.log(
                f"{stage}/{name}",
                metric,
                on_step=False,
                on_epoch=True,
                batch_size=batch.batch_size,
            )

    def _log_loss(
        self, stage: str, loss: MultiMaskLoss, batch_size: int, *, on_step: bool, on_epoch: bool
    ) -> None:
        terms = loss.as_dict()
        total = terms.pop("total").detach()
        kw: dict[str, Any] = dict(
            on_step=on_step,
            on_epoch=on_epoch,
            batch_size=batch_size,
            sync_dist=on_epoch,  # epoch means over all ranks; per-step values stay local
        )
        self.log(f"{stage}/loss", total, prog_bar=True, **kw)
        self.log_dict(
            {f"{stage}/loss_{name}": value.detach() for name, value in terms.items()}, **kw
        )

    # ------------------------------------------------------------------------ optimisation
    def configure_optimizers(self) -> Any:
        """The configured optimiser over all parameters, with the schedule if there is one."""
        optimizer = self.hparams["optimizer"].build(self.parameters())
        scheduler_config: SchedulerConfig | None = self.hparams["scheduler"]
        if scheduler_config is None or scheduler_config.name == "none":
            return optimizer
        scheduler = scheduler_config.build(optimizer, run_length=self._run_length(scheduler_config))
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": scheduler_config.interval},
        }

    def _run_length(self, config: SchedulerConfig) -> int | None:
        trainer = self._trainer
        if trainer is None:
            return None
        if config.interval == "step":
            steps = trainer.estimated_stepping_batches
            return int(steps) if steps != float("inf") else None
        epochs = trainer.max_epochs
        return int(epochs) if epochs is not None and epochs > 0 else None


def plain_hparams(hparams: Mapping[str, Any]) -> dict[str, Any]:
    """Hyperparameters with dataclasses as dicts and tuples as lists (for loggers and YAML)."""
    return to_plain(dict(hparams))
