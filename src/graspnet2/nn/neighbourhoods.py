"""Neighbourhood indices of the PointNet++ stages, computed once per sample and outside autograd.

FPS centroids, ball-query groups and 3-NN interpolation neighbours depend only on the input
coordinates, never on learned weights. :class:`NeighbourhoodPlan` computes all of them for one
sample with the CPU fast path of :mod:`graspnet2.nn.pointnet2_ops` (numpy / fpsample / cKDTree),
so that DataLoader workers can do it next to the preprocessing and the training process only
gathers and multiplies. The indices are the ones the network computes itself for a CPU tensor
(the same helper functions; a test checks that they are identical), so passing them changes
nothing in the network's output.

    plan = NeighbourhoodPlan(config.backbone)
    items = [plan.sample(points) for points in clouds]     # in a worker: (N, 3) float32 each
    batch = plan.collate(items)                            # Neighbourhoods of (B, ...) tensors
    out = net(torch.from_numpy(np.stack(clouds)), neighbourhoods=batch)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from graspnet2.nn import pointnet2_ops as ops
from graspnet2.nn.config import BackboneSpec
from graspnet2.nn.errors import NetworkError


@dataclass(frozen=True, eq=False)
class SampleNeighbourhoods:
    """The indices of one sample (numpy int64), per stage; None where a stage has none.

    Attributes:
        centroids: per SA stage, (npoint,) indices into the stage's input level (None: group-all).
        groups: per SA stage, (npoint, nsample) ball-query indices into the input level.
        neighbours: per FP stage, (N_fine, k) 3-NN indices into the coarse level (None when the
            coarse level is a single group-all point).
    """

    centroids: tuple[np.ndarray | None, ...]
    groups: tuple[np.ndarray | None, ...]
    neighbours: tuple[np.ndarray | None, ...]


@dataclass(frozen=True, eq=False)
class Neighbourhoods:
    """The indices of a batch: :class:`SampleNeighbourhoods` stacked into int64 tensors.

    Attributes:
        centroids: per SA stage, (B, npoint) or None.
        groups: per SA stage, (B, npoint, nsample) or None.
        neighbours: per FP stage, (B, N_fine, k) or None.
    """

    centroids: tuple[torch.Tensor | None, ...]
    groups: tuple[torch.Tensor | None, ...]
    neighbours: tuple[torch.Tensor | None, ...]

    def _map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> Neighbourhoods:
        def each(ts: tuple[torch.Tensor | None, ...]) -> tuple[torch.Tensor | None, ...]:
            return tuple(None if t is None else fn(t) for t in ts)

        return Neighbourhoods(each(self.centroids), each(self.groups), each(self.neighbours))

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Neighbourhoods:
        """A copy on ``device`` (Lightning moves batches with ``.to``)."""
        return self._map(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> Neighbourhoods:
        """A copy in pinned memory (the DataLoader's ``pin_memory`` calls it on batches)."""
        return self._map(lambda t: t.pin_memory())

    @property
    def batch_size(self) -> int:
        """B, the batch size of the index tensors; NetworkError when there are none."""
        for t in (*self.groups, *self.neighbours):
            if t is not None:
                return int(t.shape[0])
        raise NetworkError("Neighbourhoods without any index tensor")


@dataclass(frozen=True)
class NeighbourhoodPlan:
    """Computes the :class:`Neighbourhoods` a backbone needs, per sample or per batch.

    Picklable (a frozen dataclass of the spec), so DataLoader workers can run it.

    Args:
        spec: the backbone stages (``GraspNetConfig.backbone``).
    """

    spec: BackboneSpec

    def sample(self, points: np.ndarray) -> SampleNeighbourhoods:
        """Every stage's indices for one cloud, by the CPU fast path.

        Args:
            points: (N, 3) coordinates in the network's scaled frame, N >= ``spec.min_points()``.

        Raises:
            NetworkError: on a malformed cloud or too few points.
        """
        xyz = np.ascontiguousarray(points, dtype=np.float32)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise NetworkError(f"points must have shape (N, 3), got {xyz.shape}")
        if len(xyz) < self.spec.min_points():
            raise NetworkError(
                f"the backbone needs at least {self.spec.min_points()} points, got {len(xyz)}"
            )
        levels = [xyz]
        centroids: list[np.ndarray | None] = []
        groups: list[np.ndarray | None] = []
        for stage in self.spec.sa:
            level = levels[-1]
            if stage.group_all:
                centroids.append(None)
                groups.append(None)
                levels.append(np.zeros((1, 3), dtype=np.float32))
                continue
            assert stage.npoint is not None and stage.radius is not None
            assert stage.nsample is not None
            idx = ops.fps_numpy(level, stage.npoint)
            new_level = level[idx]
            centroids.append(idx)
            groups.append(ops.ball_query_numpy(level, new_level, stage.radius, stage.nsample))
            levels.append(new_level)
        neighbours: list[np.ndarray | None] = []
        depth = len(self.spec.sa)
        for j in range(len(self.spec.fp)):
            fine, coarse = levels[depth - j - 1], levels[depth - j]
            neighbours.append(None if len(coarse) == 1 else ops.three_nn_numpy(fine, coarse))
        return SampleNeighbourhoods(tuple(centroids), tuple(groups), tuple(neighbours))

    def collate(self, items: Sequence[SampleNeighbourhoods]) -> Neighbourhoods:
        """Stack per-sample indices into batch tensors (one copy per stage).

        Raises:
            NetworkError: on an empty batch or samples of different sizes.
        """
        if not items:
            raise NetworkError("cannot collate an empty batch of neighbourhoods")

        def stack(field: str, stage: int) -> torch.Tensor | None:
            arrays = [getattr(item, field)[stage] for item in items]
            if arrays[0] is None:
                return None
            try:
                return torch.from_numpy(np.stack(arrays))
            except ValueError as exc:
                raise NetworkError(f"{field}[{stage}]: samples differ in size ({exc})") from exc

        sa, fp = range(len(self.spec.sa)), range(len(self.spec.fp))
        return Neighbourhoods(
            centroids=tuple(stack("centroids", i) for i in sa),
            groups=tuple(stack("groups", i) for i in sa),
            neighbours=tuple(stack("neighbours", j) for j in fp),
        )

    def batch(self, points: np.ndarray | torch.Tensor) -> Neighbourhoods:
        """:meth:`sample` for every cloud of a (B, N, 3) batch, then :meth:`collate`."""
        if isinstance(points, torch.Tensor):
            points = points.detach().cpu().float().numpy()
        return self.collate([self.sample(p) for p in points])
