"""Slim a baseline training checkpoint into the small file that ships in models/baselines/.

A Lightning checkpoint of :class:`graspnet2.baselines.training.CandidateLitModule` carries the
optimiser state, loop bookkeeping and random states besides the network; the shipped file
keeps what :func:`graspnet2.baselines.planners.load_baseline` reads (``state_dict`` with
its ``net.`` keys and the ``baseline`` settings) plus plain provenance and validation metrics,
so it loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from graspnet2.atomic import atomic_open
from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.planners import CHECKPOINT_KEY, load_baseline

#: the largest file that may ship in the repository (at most 5 MB)
MAX_SHIPPED_BYTES = 5 * 1024 * 1024


def export_baseline(
    src: str | Path,
    dst: str | Path,
    metrics: dict[str, float] | None = None,
    provenance: dict[str, Any] | None = None,
    max_bytes: int | None = MAX_SHIPPED_BYTES,
) -> dict[str, Any]:
    """Write the slim checkpoint of ``src`` to ``dst`` (atomically).

    Args:
        src: a baseline training checkpoint (or an already slim one).
        dst: the output path.
        metrics: validation metrics to embed (plain floats).
        provenance: where it came from (plain values: run directory, data, train time).
        max_bytes: refuse to write a larger file (None: no limit).

    Returns:
        The saved dict.

    Raises:
        BaselineError: ``src`` is not a baseline checkpoint, or the result is too large.
    """
    _, spec = load_baseline(src)  # validates: kind, settings, weights fit the network
    ckpt = torch.load(src, map_location="cpu", weights_only=True)
    state = {k: v.clone() for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    out: dict[str, Any] = {
        "state_dict": state,
        CHECKPOINT_KEY: spec,
        "metrics": {k: float(v) for k, v in (metrics or {}).items()},
        "provenance": dict(provenance or {}),
    }
    for key in ("epoch", "global_step"):
        if key in ckpt:
            out["provenance"].setdefault(key, int(ckpt[key]))
    dst = Path(dst)
    with atomic_open(dst, "wb") as handle:
        torch.save(out, handle)
    size = dst.stat().st_size
    if max_bytes is not None and size > max_bytes:
        dst.unlink()
        raise BaselineError(f"{dst}: {size} bytes, more than the {max_bytes} allowed")
    load_baseline(dst, spec["net_kind"])  # the written file builds the same network
    return out
