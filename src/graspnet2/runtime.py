"""Process-wide settings of a training process: torch threads, the training path, glibc's allocator.

Training allocates and frees many tensors of 30-70 MB per step. glibc serves every allocation
above its mmap threshold (at most 32 MiB) with a fresh ``mmap`` and unmaps it on free, so each
such tensor is paid for again in page faults when it is first written: about 280k minor faults
and 15 % of the CPU time of a training step at batch 8 x 8192 points (docs/training.md).
:func:`retain_freed_memory` turns ``mmap`` off for the heap (``M_MMAP_MAX = 0``) and stops
trimming it (``M_TRIM_THRESHOLD``), so freed blocks are reused. The price is that the process
keeps its peak memory until it exits. Not glibc (macOS, musl): a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import platform

from graspnet2.exceptions import Graspnet2Error
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_GLIBC_DEFAULT_MMAP_MAX = 65536
_GLIBC_DEFAULT_TRIM_THRESHOLD = 128 * 1024
_KEEP_TRIM_THRESHOLD = 2**31 - 1


class RuntimeConfigError(Graspnet2Error, ValueError):
    """A runtime setting is out of range."""


def _libc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def retain_freed_memory(enabled: bool = True) -> bool:
    """Make glibc reuse freed memory instead of unmapping it (or restore its defaults).

    Affects allocations made afterwards, in this process and in processes forked from it.

    Args:
        enabled: True to keep freed memory; False to restore glibc's defaults and give the free
            memory at the top of the heap back (``malloc_trim``).

    Returns:
        Whether the setting was applied (False where the C library is not glibc).
    """
    libc = _libc()
    if libc is None:
        return False
    if enabled:
        ok = libc.mallopt(_M_MMAP_MAX, 0) and libc.mallopt(_M_TRIM_THRESHOLD, _KEEP_TRIM_THRESHOLD)
    else:
        ok = libc.mallopt(_M_MMAP_MAX, _GLIBC_DEFAULT_MMAP_MAX) and libc.mallopt(
            _M_TRIM_THRESHOLD, _GLIBC_DEFAULT_TRIM_THRESHOLD
        )
        libc.malloc_trim(0)
    return bool(ok)


@frozen_config(RuntimeConfigError, coerce=True)
class RuntimeConfig:
    """Settings of a training process (conf/train.yaml ``runtime``).

    Attributes:
        torch_threads: intra-op threads of torch; None keeps torch's default (one per core).
        retain_freed_memory: see :func:`retain_freed_memory` (CPU training: about 15 % faster).
        train_path: ``"fast"`` or ``"reference"`` (graspnet2.nn.train_ops).
    """

    torch_threads: int | None = checked(None, ge=1, note="None: torch's default")
    retain_freed_memory: bool = True
    train_path: str = checked("fast", choices=("fast", "reference"))


def apply_runtime(config: RuntimeConfig) -> None:
    """Apply ``config`` to this process (threads, allocator, training path)."""
    import torch

    from graspnet2.nn import train_ops

    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    if config.retain_freed_memory and not retain_freed_memory(True):
        log.info("retain_freed_memory: not a glibc process, left as it is")
    train_ops.set_train_path(config.train_path)  # type: ignore[arg-type]
    log.info(
        "runtime: %d torch threads, retain freed memory %s, training path %s",
        torch.get_num_threads(),
        config.retain_freed_memory,
        config.train_path,
    )
