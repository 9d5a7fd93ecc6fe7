"""Is a torch device there? One answer for the CLI, the trainer and the Python API.

``torch.device("cuda")`` on a CPU-only torch is accepted and only fails at the first tensor
moved there, with a raw ``AssertionError`` ("Torch not compiled with CUDA enabled"); Lightning
says "No supported gpu backend found!". :func:`device_problem` says instead what this torch
has, so each caller can name its own key (``predictor.device``, ``trainer=cpu``).
"""

from __future__ import annotations

from typing import Any


def cuda_problem() -> str | None:
    """Why CUDA cannot be used here (None: it can)."""
    import torch

    if torch.cuda.is_available():
        return None
    build = "a CPU-only build" if torch.version.cuda is None else "no CUDA device is visible"
    return f"this torch {torch.__version__} has no CUDA ({build})"


def device_problem(device: Any) -> str | None:
    """Why ``device`` (a string or torch.device) cannot be used here (None: it can); a name
    torch does not know gives a reason starting "is not a torch device".
    """
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        return f"is not a torch device ({exc}); use cpu or cuda"
    if dev.type == "cuda":
        problem = cuda_problem()
        if problem is not None:
            return problem
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            return f"only {torch.cuda.device_count()} CUDA device(s) are visible"
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        return "MPS is not available here"
    return None
