"""Classifiers of the sampling baselines: a small PointNet (PointNetGPD) and a small GQ-CNN.

Both are plain ``nn.Module`` s returning one logit per grasp candidate (the success
probability is its sigmoid), sized for CPU training; their configs are frozen dataclasses
with ``to_dict`` / ``from_dict`` so that a checkpoint rebuilds them.

* :class:`PointNetClassifier` (PointNetGPD, Liang et al. 2019): a shared per-point MLP
  3 -> 64 -> 128 -> 256 (1x1 convolutions with BatchNorm and ReLU; PointNetGPD's PointNetCls
  goes to 1024), a max-pool over the points (order invariant), then an MLP 256 -> 128 -> 1
  with dropout. Input (B, P, 3): the normalised closing-region points of
  ``baselines/features.py``. About 76 k parameters.
* :class:`GQCNN` (Dex-Net 2.0, Mahler et al. 2017), reduced: image branch conv 5x5 16 -> conv
  5x5 16 -> max-pool 2 -> conv 3x3 32 -> conv 3x3 32 -> max-pool 2 -> fc 128; gripper-depth
  branch fc 1 -> 16; the concatenation -> fc 64 -> 1. Dex-Net's widths are 64 channels and
  1024-unit fully connected layers. Inputs: (B, 1, S, S) relative depth crop and (B, 1)
  gripper depth. About 0.29 M parameters at S = 32 (the first fc layer dominates).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor, nn

from graspnet2.nn.errors import NetworkConfigError
from graspnet2.plain import build
from graspnet2.validation import checked, frozen_config


@frozen_config(NetworkConfigError, prefix="PointNetClassifierConfig.", coerce=True)
class PointNetClassifierConfig:
    """Attributes: point_mlp: widths of the shared per-point layers (the last is the global
    feature); head: hidden widths after the max-pool; dropout: before the last layer.
    """

    point_mlp: tuple[int, ...] = checked((64, 128, 256), ge=1, nonempty=True)
    head: tuple[int, ...] = checked((128,), ge=1)
    dropout: float = checked(0.3, ge=0, lt=1)

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form for hyperparameters and checkpoints (lists, not tuples)."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


class PointNetClassifier(nn.Module):
    """PointNet on a candidate's closing-region points: (B, P, 3) -> logits (B,)."""

    def __init__(self, config: PointNetClassifierConfig | None = None) -> None:
        super().__init__()
        self.config = config or PointNetClassifierConfig()
        layers: list[nn.Module] = []
        c_in = 3
        for c in self.config.point_mlp:
            layers += [nn.Conv1d(c_in, c, 1), nn.BatchNorm1d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.point_mlp = nn.Sequential(*layers)
        head: list[nn.Module] = []
        for c in self.config.head:
            head += [nn.Linear(c_in, c), nn.BatchNorm1d(c), nn.ReLU(inplace=True)]
            c_in = c
        head += [nn.Dropout(self.config.dropout), nn.Linear(c_in, 1)]
        self.head = nn.Sequential(*head)

    def forward(self, points: Tensor) -> Tensor:
        """Args: points (B, P, 3) float. Returns: (B,) logits."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise NetworkConfigError(f"points must have shape (B, P, 3), got {tuple(points.shape)}")
        feat = self.point_mlp(points.transpose(1, 2)).amax(dim=2)
        return self.head(feat).squeeze(-1)


@frozen_config(NetworkConfigError, prefix="GQCNNConfig.", coerce=True)
class GQCNNConfig:
    """Attributes: crop_px: input side S; conv: channels of the four 5x5, 5x5, 3x3, 3x3
    convolutions (max-pool after the 2nd and 4th); fc: image-branch width; pose: gripper-depth
    branch width; merge: width after concatenation; dropout: before the last layer.
    """

    crop_px: int = checked(32, ge=8, multiple_of=4, note="two max-pools halve it twice")
    conv: tuple[int, int, int, int] = checked((16, 16, 32, 32), ge=1)
    fc: int = checked(128, ge=1)
    pose: int = checked(16, ge=1)
    merge: int = checked(64, ge=1)
    dropout: float = checked(0.3, ge=0, lt=1)

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form for hyperparameters and checkpoints (lists, not tuples)."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


class GQCNN(nn.Module):
    """Grasp-quality CNN: (depth crop (B, 1, S, S), gripper depth (B, 1)) -> logits (B,)."""

    def __init__(self, config: GQCNNConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or GQCNNConfig()
        c1, c2, c3, c4 = cfg.conv
        self.image = nn.Sequential(
            nn.Conv2d(1, c1, 5, padding=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 5, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
            nn.Conv2d(c2, c3, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(c3, c4, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
            nn.Flatten(),
            nn.Linear(c4 * (cfg.crop_px // 4) ** 2, cfg.fc),
            nn.ReLU(inplace=True),
        )
        self.pose = nn.Sequential(nn.Linear(1, cfg.pose), nn.ReLU(inplace=True))
        self.merge = nn.Sequential(
            nn.Linear(cfg.fc + cfg.pose, cfg.merge),
            nn.ReLU(inplace=True),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.merge, 1),
        )

    def forward(self, image: Tensor, gripper_depth: Tensor) -> Tensor:
        """Args: image (B, 1, S, S); gripper_depth (B, 1). Returns: (B,) logits."""
        S = self.config.crop_px
        if image.ndim != 4 or tuple(image.shape[1:]) != (1, S, S):
            raise NetworkConfigError(
                f"image must have shape (B, 1, {S}, {S}), got {tuple(image.shape)}"
            )
        feat = torch.cat([self.image(image), self.pose(gripper_depth.reshape(-1, 1))], dim=1)
        return self.merge(feat).squeeze(-1)


#: name -> (network class, config class): how a checkpoint's ``net_kind`` is rebuilt.
BASELINE_NETS: dict[str, tuple[type[nn.Module], type[Any]]] = {
    "pointnetgpd": (PointNetClassifier, PointNetClassifierConfig),
    "gqcnn": (GQCNN, GQCNNConfig),
}


def build_baseline_net(kind: str, config: dict[str, Any] | None = None) -> nn.Module:
    """A baseline network from its kind ("pointnetgpd" or "gqcnn") and config dict: what a
    baseline checkpoint records (:func:`graspnet2.baselines.planners.load_baseline`). Config
    files name the class instead (conf/model/gqcnn.yaml: ``_target_: ...networks.GQCNN``).

    Raises:
        NetworkConfigError: unknown kind or config key.
    """
    if kind not in BASELINE_NETS:
        raise NetworkConfigError(
            f"unknown baseline network {kind!r}; known: {sorted(BASELINE_NETS)}"
        )
    net_cls, cfg_cls = BASELINE_NETS[kind]
    return net_cls(build(cfg_cls, dict(config or {}), f"{kind} config", NetworkConfigError))


def baseline_net_kind(net: nn.Module) -> str:
    """The kind name of a baseline network instance."""
    for kind, (net_cls, _) in BASELINE_NETS.items():
        if isinstance(net, net_cls):
            return kind
    raise NetworkConfigError(f"{type(net).__name__} is not a baseline network")
