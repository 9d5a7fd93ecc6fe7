"""Typed, validated specifications of the network: SA/FP stage lists, the head, the whole net.

The backbone is declared as data, e.g. conf/model/paper.yaml::

    backbone:
      sa: [{npoint: 1024, radius: 0.1, nsample: 32, mlp: [32, 32, 64]}, ...]
      fp: [{mlp: [256, 256]}, ...]
    head: {hidden: 128, dropout: 0.5}

:meth:`GraspNetConfig.from_plain` takes exactly that structure (plain dicts and lists, e.g.
what ``OmegaConf.to_container`` returns) through the shared :func:`graspnet2.plain.build`,
and raises :class:`NetworkConfigError` naming the path of an unknown key or a bad value.
Radii are in the network's scaled frame (metres / M, M = 0.33).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspnet2.nn.errors import NetworkConfigError
from graspnet2.plain import build, to_plain
from graspnet2.validation import checked, frozen_config, spec


@frozen_config(NetworkConfigError, prefix="SAStageSpec.", coerce=True)
class SAStageSpec:
    """One set abstraction level SA(K, r, [l_1..l_d]) (PointNet++).

    Attributes:
        mlp: widths l_1..l_d of the shared MLP (1x1 conv + BatchNorm + ReLU each).
        npoint: K, the number of centroids (FPS); None groups all points into one region
            (then ``radius`` and ``nsample`` must be None too).
        radius: r, the ball radius in the scaled frame.
        nsample: neighbours per ball (the k nearest within r, see pointnet2_ops.ball_query).
    """

    mlp: tuple[int, ...] = field(metadata=spec(ge=1, nonempty=True))
    npoint: int | None = checked(None, ge=1, note="None: one group of all points")
    radius: float | None = checked(None, gt=0, note="None only when npoint is")
    nsample: int | None = checked(None, ge=1, note="None only when npoint is")

    def __post_init__(self) -> None:
        if {self.radius is None, self.nsample is None} != {self.npoint is None}:
            raise NetworkConfigError(
                "SAStageSpec: a group-all stage (npoint null) takes radius and nsample null, a "
                f"stage of centroids needs both; got npoint={self.npoint}, radius={self.radius}, "
                f"nsample={self.nsample}"
            )

    @property
    def group_all(self) -> bool:
        """Whether this stage pools the whole cloud into one global feature."""
        return self.npoint is None

    @property
    def out_channels(self) -> int:
        """C_out, the width of the stage's last shared-MLP layer."""
        return self.mlp[-1]


@frozen_config(NetworkConfigError, prefix="FPStageSpec.", coerce=True)
class FPStageSpec:
    """One feature propagation level FP(l_1..l_d): 3-NN interpolation, skip concat, shared MLP."""

    mlp: tuple[int, ...] = field(metadata=spec(ge=1, nonempty=True))

    @property
    def out_channels(self) -> int:
        """C_out, the width of the stage's last shared-MLP layer."""
        return self.mlp[-1]


@frozen_config(NetworkConfigError, prefix="BackboneSpec.", coerce=True)
class BackboneSpec:
    """A PointNet++ segmentation backbone: SA levels down, then as many FP levels back up.

    FP stage i (0-based) interpolates from level L - i to level L - i - 1, where level 0 is the
    input cloud (L = len(sa)), so the last FP stage returns one feature per input point.

    Attributes:
        sa: the set abstraction stages, input side first.
        fp: the feature propagation stages, coarsest first; ``len(fp) == len(sa)``.
        in_channels: per-point input features besides xyz (0: coordinates only, the paper).
    """

    sa: tuple[SAStageSpec, ...] = field(metadata=spec(nonempty=True))
    fp: tuple[FPStageSpec, ...] = field(metadata=spec())
    in_channels: int = checked(0, ge=0)

    def __post_init__(self) -> None:
        if len(self.fp) != len(self.sa):
            raise NetworkConfigError(
                f"BackboneSpec: {len(self.sa)} SA stages need as many FP stages to return "
                f"per-point features, got {len(self.fp)}"
            )
        previous: int | None = None  # points of the previous level (a group-all level has 1)
        for i, stage in enumerate(self.sa):
            if stage.npoint is not None and previous is not None and stage.npoint > previous:
                raise NetworkConfigError(
                    f"BackboneSpec.sa[{i}]: npoint {stage.npoint} exceeds the previous level's "
                    f"{previous} points"
                )
            previous = 1 if stage.group_all else stage.npoint

    @property
    def out_channels(self) -> int:
        """The per-point feature width the heads get: the last FP stage's output."""
        return self.fp[-1].out_channels

    def level_channels(self) -> tuple[int, ...]:
        """Feature channels of levels 0..L (level 0: the input features)."""
        return (self.in_channels,) + tuple(s.out_channels for s in self.sa)

    def min_points(self) -> int:
        """The fewest input points this backbone accepts (the first FPS needs npoint of them)."""
        return self.sa[0].npoint or 1


@frozen_config(NetworkConfigError, prefix="HeadSpec.", coerce=True)
class HeadSpec:
    """The two 1-D convolutions after the backbone (paper V).

    Attributes:
        hidden: width of the first convolution (Conv1d + BatchNorm + ReLU).
        dropout: dropout probability after it (0 disables it).
        rotation_bins: K: classify the opening vector's angle about n into K bins of pi / K
            (multi-label over every valid rotation, ``data/rotation_bins.py``) instead of
            regressing it (None, the paper's eq. 8).
    """

    hidden: int = checked(128, ge=1)
    dropout: float = checked(0.5, ge=0, lt=1)
    rotation_bins: int | None = checked(None, ge=2, le=63)


@dataclass(frozen=True)
class GraspNetConfig:
    """The whole network: a backbone and the grasp head."""

    backbone: BackboneSpec
    head: HeadSpec = HeadSpec()

    @classmethod
    def from_plain(cls, values: Mapping[str, Any]) -> GraspNetConfig:
        """Build from ``{backbone: {sa: [...], fp: [...], in_channels?}, head?: {...}}``, e.g.
        a model node (its ``_target_``, :meth:`GraspNet.from_spec`, is ignored) or the copy a
        checkpoint keeps.

        Raises:
            NetworkConfigError: on an unknown or missing key (naming its path and the valid
                keys) or an invalid value.
        """
        return build(cls, values, "model", NetworkConfigError)

    @classmethod
    def from_yaml(cls, path: str | Path) -> GraspNetConfig:
        """Read a conf/model/*.yaml file (plain YAML, no interpolation) with :meth:`from_plain`."""
        import yaml

        with open(path) as f:
            values = yaml.safe_load(f)
        try:
            return cls.from_plain(values)
        except NetworkConfigError as exc:
            raise NetworkConfigError(f"{path}: {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form :meth:`from_plain` reads (lists, not tuples)."""
        return to_plain(dataclasses.asdict(self))
