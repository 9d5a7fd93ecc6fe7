"""Lightning callback: during validation, write an .rrd of a few scenes with predicted grasps.

Each logged scene shows the input cloud (world frame) coloured by predicted category probability
and the top predicted grasps (category probability above the threshold) coloured red to green by
predicted score, at the approach distance of eq. 4 computed from the cloud
(``graspnet2.geometry.approach``); labelled positives are shown for comparison.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import rerun as rr
import torch
from lightning.pytorch.utilities.types import STEP_OUTPUT

from graspnet2.data.datamodule import SceneBatch
from graspnet2.geometry.approach import ApproachConfig, CloudIndex, approach_distance
from graspnet2.geometry.grasp import GraspBatch, orthogonalize_opening
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.nn.heads import GraspNetOutput
from graspnet2.vis.gripper_lines import grasp_outlines, red_to_green, score_colours
from graspnet2.vis.recording import rrd_file


class RerunPredictionCallback(L.Callback):
    """Save ``<out_dir>/val_epoch{E:03d}.rrd`` from the first validation batch of an epoch.

    Args:
        out_dir: folder of the .rrd files (the run directory's rerun/).
        num_samples: samples of the first batch to log.
        max_grasps: most grasps drawn per sample.
        every_n_epochs: log every this many epochs.
        category_threshold: points above it count as predicted grasps.
        draw_depth_m: fallback approach distance where eq. 4 finds the gripper blocked.
        gripper: the gripper to draw (default: the paper's 60 mm gripper).
    """

    def __init__(
        self,
        out_dir: str | Path,
        num_samples: int = 2,
        max_grasps: int = 60,
        every_n_epochs: int = 1,
        category_threshold: float = 0.5,
        draw_depth_m: float = 0.02,
        gripper: GripperSpec | None = None,
    ) -> None:
        super().__init__()
        self.out_dir = Path(out_dir)
        self.num_samples = num_samples
        self.max_grasps = max_grasps
        self.every_n_epochs = max(1, every_n_epochs)
        self.category_threshold = category_threshold
        self.draw_depth_m = draw_depth_m
        self.gripper = gripper or GripperSpec()
        self.written: list[Path] = []

    def on_validation_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: STEP_OUTPUT,
        batch: SceneBatch,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        """Write the first validation batch's predictions as an .rrd every ``every_n_epochs``."""
        if batch_idx != 0 or trainer.sanity_checking or trainer.global_rank != 0:
            return
        if trainer.current_epoch % self.every_n_epochs:
            return
        net = pl_module.net
        if not isinstance(net, torch.nn.Module):
            raise TypeError(
                f"{type(self).__name__} needs a LightningModule whose .net is the network"
            )
        with torch.no_grad():
            pred = net(batch.points)
        path = self.out_dir / f"val_epoch{trainer.current_epoch:03d}.rrd"
        self.written.append(write_prediction_rrd(path, batch, pred, self, trainer.current_epoch))


def write_prediction_rrd(
    path: Path, batch: SceneBatch, pred: GraspNetOutput, cfg: RerunPredictionCallback, epoch: int
) -> Path:
    """Write the .rrd of the first ``cfg.num_samples`` samples of a batch."""
    with rrd_file("graspnet2_validation", path) as rec:
        B = min(cfg.num_samples, batch.points.shape[0])
        for b in range(B):
            rec.set_time("sample", sequence=b)
            scale = float(batch.scale[b])
            centroid = batch.centroid[b].detach().cpu().numpy()
            pts = batch.points[b].detach().cpu().numpy() * scale + centroid
            prob = pred.category_prob[b].detach().cpu().numpy()
            score = pred.score[b].detach().cpu().numpy()
            entity = f"val/epoch{epoch}/sample{b}"
            rec.log(f"{entity}/cloud", rr.Points3D(pts, colors=red_to_green(prob), radii=0.0008))
            labels = batch.labels[b].detach().cpu().numpy()
            masks = batch.masks[b].detach().cpu().numpy()
            positive = (masks[:, 2] > 0) & (labels[:, 6] > 0.5)
            if positive.any():
                rec.log(
                    f"{entity}/label_positives",
                    rr.Points3D(pts[positive], colors=(40, 90, 255), radii=0.002),
                )
            chosen = np.flatnonzero(prob > cfg.category_threshold)
            chosen = chosen[np.argsort(-score[chosen])][: cfg.max_grasps]
            if len(chosen):
                n = pred.normal[b].detach().cpu().numpy()[chosen].astype(np.float64)
                r = pred.rotation_projected[b].detach().cpu().numpy()[chosen].astype(np.float64)
                ok = np.linalg.norm(np.cross(n, r), axis=1) > 1e-3
                if ok.any():
                    n_ok = n[ok] / np.linalg.norm(n[ok], axis=1, keepdims=True)
                    r_ok = orthogonalize_opening(n_ok, r[ok])
                    depth = approach_distance(
                        CloudIndex(pts), pts[chosen][ok], n_ok, r_ok, cfg.gripper, ApproachConfig()
                    )
                    depth = np.where(depth > 0, depth, cfg.draw_depth_m)
                    grasps = GraspBatch.create(pts[chosen][ok], n_ok, r_ok, depth)
                    strips = grasp_outlines(grasps.poses(), cfg.gripper)
                    colours = np.repeat(score_colours(score[chosen][ok]), 2, axis=0)
                    rec.log(
                        f"{entity}/predicted_grasps",
                        rr.LineStrips3D(strips, colors=colours, radii=0.0004),
                    )
    return path
