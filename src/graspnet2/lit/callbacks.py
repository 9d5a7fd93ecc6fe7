"""Lightning callbacks: random states that make a resumed training the same as an uninterrupted
one, and the batch size the throughput monitor counts.
"""

from __future__ import annotations

import random
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import ThroughputMonitor


class RngStateCheckpoint(L.Callback):
    """Keep the global random states (torch, CUDA, numpy, Python) in every checkpoint.

    Lightning restores the weights, optimiser, schedulers, loops and callbacks from a
    checkpoint, but not the global generators: a resumed run would draw other dropout masks
    and DataLoader worker seeds than the run it continues. Every checkpoint of this project is
    written at the end of a training epoch (after validation), so the states saved here are
    those the next epoch starts from; restoring them on resume makes ``kill -9`` + rerun end
    with the same weights as a run that was never interrupted.

    The states are stored as tensors and plain Python values only, so the checkpoint still
    loads with ``torch.load(weights_only=True)``.
    """

    def state_dict(self) -> dict[str, Any]:
        """The global generators' states, as tensors and plain values (weights_only loads them)."""
        kind, keys, pos, has_gauss, cached = np.random.get_state()
        state: dict[str, Any] = {
            "torch": torch.get_rng_state(),
            "numpy": {
                "kind": str(kind),
                "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
                "pos": int(pos),
                "has_gauss": int(has_gauss),
                "cached_gaussian": float(cached),
            },
            "python": _python_state(),
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore the states :meth:`state_dict` saved (none in checkpoints older than it)."""
        if not state_dict:  # a checkpoint written before this callback existed
            return
        torch.set_rng_state(state_dict["torch"])
        np_state = state_dict["numpy"]
        np.random.set_state(
            (
                np_state["kind"],
                np_state["keys"].numpy().astype(np.uint32),
                np_state["pos"],
                np_state["has_gauss"],
                np_state["cached_gaussian"],
            )
        )
        version, internal, gauss = state_dict["python"]
        random.setstate((version, tuple(internal), gauss))
        cuda = state_dict.get("cuda")
        if cuda is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(cuda)


def _python_state() -> tuple[int, list[int], float | None]:
    version, internal, gauss = random.getstate()
    return version, list(internal), gauss


def batch_size_of(batch: Any) -> int:
    """Samples in a training batch: ``SceneBatch.batch_size``, the length of a candidate batch's
    ``label`` (the baselines' dict batches), or a tensor's first dimension.

    The count :class:`SampleThroughput` logs.
    """
    size = getattr(batch, "batch_size", None)
    if size is None and isinstance(batch, dict):
        size = len(batch["label"])
    if size is None:
        size = len(batch)
    return int(size)


class SampleThroughput(ThroughputMonitor):
    """Lightning's ``ThroughputMonitor`` counting this project's batches (:func:`batch_size_of`).

    Logs ``train/samples_per_sec``, ``train/samples`` (seen in this fit) and ``train/time``:
    the samples/s and samples seen of docs/model_card.md. A class rather than a config
    ``batch_size_fn``, so the resolved configs of ``scripts/train_resolved.py`` need no Hydra.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(batch_size_fn=batch_size_of, **kwargs)
