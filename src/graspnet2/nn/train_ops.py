"""The fast training path's autograd pieces, and the switch between it and the reference path.

Training (not inference) of the paper stack on the 2-core CPU spent a large share of its time in
places that these replace with the same maths (docs/training.md has the profile):

* the max-pool over each ball, ``amax(dim=2)``, whose backward is four dense passes over the
  (B, S, K, C) activations (compare with the max, count ties, divide, copy);
  :func:`max_over_neighbours` takes the max with its index (``max_pool2d`` on a channels-last
  view: one vectorised pass) and its backward scatters the gradient into one zero tensor;
* ``nn.Dropout``, whose CPU Bernoulli sampler draws one random number per element;
  :func:`dropout` draws one random byte per element from 64-bit words (exact keep probability
  for ``p`` a multiple of 1/256, such as the paper's 0.5);
* the 3-NN interpolation's k gathers and k scatter-adds: :func:`three_interpolate` is one CSR
  sparse product forward and one with the transpose backward.

``"reference"`` (:func:`use_train_path`) restores the previous path everywhere (the benchmark's
and the tests' baseline); ``"fast"`` is the default.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from typing import Any, Literal

import torch
import torch.nn.functional as F

from graspnet2.nn.errors import NetworkError

TrainPath = Literal["fast", "reference"]
_PATHS = ("fast", "reference")
_path: TrainPath = "fast"


def set_train_path(path: TrainPath) -> None:
    """Choose the training path of every module (``"fast"`` or ``"reference"``)."""
    global _path
    if path not in _PATHS:
        raise NetworkError(f"unknown training path {path!r}; expected one of {list(_PATHS)}")
    _path = path


def get_train_path() -> TrainPath:
    """The training path the modules use now (``"fast"`` unless :func:`set_train_path` says)."""
    return _path


@contextlib.contextmanager
def use_train_path(path: TrainPath) -> Iterator[None]:
    """Context manager that sets the training path and restores the previous one on exit."""
    previous = _path
    set_train_path(path)
    try:
        yield
    finally:
        set_train_path(previous)


def fast_training() -> bool:
    """Whether the modules train on the fast path (the module docstring lists what it swaps)."""
    return _path == "fast"


# ----------------------------------------------------------------------------------------------
# Max over each neighbourhood


class _MaxOverNeighbours(torch.autograd.Function):
    # ctx is Any as in torch's own signatures: forward sets attributes on it for backward
    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, group: int) -> torch.Tensor:
        rows, channels = x.shape
        groups = rows // group
        # (1, C, G, K) with channels-last strides is the same memory as x: max_pool2d's
        # channels-last kernel reduces over K for all C at once and returns flat row indices.
        view = x.view(1, groups, group, channels).permute(0, 3, 1, 2)
        values, idx = F.max_pool2d(view, (1, group), return_indices=True)
        ctx.save_for_backward(idx.view(channels, groups).t())
        ctx.rows = rows
        return values.view(channels, groups).t()

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (idx,) = ctx.saved_tensors
        out = grad.new_zeros(ctx.rows, grad.shape[1])
        out.scatter_(0, idx, grad)
        return out, None


def max_over_neighbours(x: torch.Tensor, group: int) -> torch.Tensor:
    """Max over consecutive groups of rows: ``x.view(G, group, C).amax(1)`` with a cheap backward.

    The gradient goes to one maximal row per group and channel (``amax`` splits it among tied
    rows). Ties arise between identical rows (a ball padded with its nearest point), whose
    gradients end in the same source point, so the network's gradients are the same.

    Args:
        x: (G * group, C) contiguous rows, each group the ``group`` neighbours of one centroid.
        group: rows per group (nsample).

    Returns:
        (G, C).
    """
    if x.dim() != 2 or x.shape[0] % group:
        raise NetworkError(f"x must be (G * {group}, C), got {tuple(x.shape)}")
    return _MaxOverNeighbours.apply(x.contiguous(), group)


# ----------------------------------------------------------------------------------------------
# Dropout

#: Keep probabilities that :func:`dropout` draws exactly from bytes: multiples of 1/256.
_BYTE_LEVELS = 256


def dropout_keep_mask(
    shape: torch.Size | tuple[int, ...], p: float, generator: torch.Generator | None = None
) -> torch.Tensor:
    """A bool mask of ``shape`` with each entry True with probability ``1 - p``.

    One random byte per element, taken from 64-bit random words (8 bytes per draw of torch's
    generator), compared with ``p * 256``: exact for ``p`` a multiple of 1/256.

    Raises:
        NetworkError: for ``p`` that is not a multiple of 1/256 in [0, 1).
    """
    threshold = p * _BYTE_LEVELS
    if not (0 <= p < 1 and threshold == int(threshold)):
        raise NetworkError(f"dropout_keep_mask needs p = k/256 in [0, 1), got {p}")
    numel = 1
    for n in shape:
        numel *= int(n)
    words = torch.empty((numel + 7) // 8, dtype=torch.int64)
    words.random_(torch.iinfo(torch.int64).min, None, generator=generator)  # all 64 bits
    return words.view(torch.uint8)[:numel].view(shape) >= int(threshold)


class _Scale(torch.autograd.Function):
    """``x * factor`` for a constant tensor ``factor`` (no gradient), saving only ``factor``."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(factor)
        return torch.mul(x, factor)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (factor,) = ctx.saved_tensors
        return torch.mul(grad, factor), None


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Inverted dropout like ``F.dropout``: zero each entry with probability ``p``, scale the
    rest by ``1 / (1 - p)``; the identity when not training or ``p == 0``.

    On the fast path and a CPU tensor with ``p`` a multiple of 1/256 the mask comes from
    :func:`dropout_keep_mask`; otherwise this is ``F.dropout``.
    """
    if not training or p == 0:
        return x
    if not fast_training() or x.device.type != "cpu" or p * _BYTE_LEVELS != int(p * _BYTE_LEVELS):
        return F.dropout(x, p, training=True)
    # The kept entries' scale as a float tensor: one multiplication forward and one backward
    # (a bool mask would be converted to float in both).
    factor = dropout_keep_mask(x.shape, p).to(x.dtype).div_(1.0 - p)  # as F.dropout on a CPU
    return _Scale.apply(x, factor)


# ----------------------------------------------------------------------------------------------
# Interpolation as a sparse matrix product


class _SparseRows(torch.autograd.Function):
    """``matrix @ features`` for a constant CSR ``matrix``; the backward is ``matrix.T @ grad``."""

    @staticmethod
    def forward(ctx: Any, features: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
        ctx.matrix = matrix
        return matrix @ features

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
            transposed = ctx.matrix.t().to_sparse_csr()
        return transposed @ grad.contiguous(), None


def three_interpolate(
    features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    """:func:`graspnet2.nn.pointnet2_ops.three_interpolate` as one CSR matrix product.

    The interpolation matrix (N rows of k weights) is built from ``idx`` and ``weight`` and the
    backward multiplies by its transpose, instead of k gathers and k scatter-adds. Used on the
    fast training path for CPU tensors whose weights need no gradient (they depend only on the
    coordinates); otherwise the gather version.

    Args:
        features: (B, M, C) features of the M known points.
        idx: (B, N, k) int64 rows into M of each of the N points' k neighbours.
        weight: (B, N, k) the neighbours' interpolation weights.

    Returns:
        (B, N, C).
    """
    from graspnet2.nn import pointnet2_ops as ops  # the reference of the same op

    if (
        not fast_training()
        or features.device.type != "cpu"
        or weight.requires_grad
        or not features.requires_grad
    ):
        return ops.three_interpolate(features, idx, weight)
    batch, num_known, channels = features.shape
    _, num_points, k = idx.shape
    cols = idx + torch.arange(batch, device=idx.device).view(batch, 1, 1) * num_known
    crow = torch.arange(0, batch * num_points * k + 1, k, device=idx.device)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        matrix = torch.sparse_csr_tensor(
            crow,
            cols.reshape(-1),
            weight.reshape(-1).to(features.dtype),
            size=(batch * num_points, batch * num_known),
        )
    out = _SparseRows.apply(features.reshape(batch * num_known, channels), matrix)
    return out.view(batch, num_points, channels)
