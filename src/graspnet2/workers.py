"""Worker processes that never outlive the run that started them.

``timeout`` and SLURM pre-emption send SIGTERM, whose default action ends a Python process at
once, without ``finally`` blocks: a process pool's workers were left running under PID 1,
still writing. Here

* :func:`stop_on_signals` turns SIGTERM / SIGHUP into ``SystemExit(128 + signum)`` in the
  main thread, so context managers (pools, child processes, temporary files) clean up;
* :func:`run_jobs` spreads one job list over this machine's cores with a progress bar
  (across machines, pipelines split their jobs by ``shard.index/shard.count`` and a Hydra
  launcher runs the shards);
* :func:`process_pool` is a spawn-context ``ProcessPoolExecutor`` whose workers are
  terminated when the block is left by any exception (that signal, Ctrl-C, a failed job), and
  whose workers ask the kernel to SIGTERM them when the parent dies without cleaning up
  (``kill -9``; Linux ``PR_SET_PDEATHSIG``).

Every job of this project writes its output atomically, so a worker stopped mid-job leaves
nothing half-written, and the same command run again resumes.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, TypeVar

from tqdm import tqdm

log = logging.getLogger(__name__)

J = TypeVar("J")
R = TypeVar("R")

#: Signals that ask a run to stop (``timeout``, ``kill``, SLURM pre-emption, a closed terminal).
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux; elsewhere a
    no-op).
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):  # no prctl: the parent's own cleanup still applies
        return


@contextlib.contextmanager
def stop_on_signals(signals: tuple[int, ...] = STOP_SIGNALS) -> Iterator[None]:
    """Within the block, SIGTERM / SIGHUP raise ``SystemExit(128 + signum)`` (main thread only;
    elsewhere the block runs unchanged). The previous handlers come back afterwards.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        log.warning(
            "received %s: stopping the workers; run the same command again to resume",
            signal.Signals(signum).name,
        )
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _init_worker(
    parent_pid: int, initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]
) -> None:
    die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    # Ctrl-C reaches the whole process group: the parent stops the workers, so they need not
    # each print a KeyboardInterrupt traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


def terminate_pool(pool: ProcessPoolExecutor, timeout_s: float = 5.0) -> None:
    """Cancel the pending jobs of ``pool`` and end its worker processes (SIGTERM, then SIGKILL
    after ``timeout_s``).
    """
    # the executor keeps no public list of its processes before Python 3.14
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout_s)
        if process.is_alive():
            process.kill()
            process.join(timeout_s)


@contextlib.contextmanager
def process_pool(
    workers: int,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
) -> Iterator[ProcessPoolExecutor]:
    """A spawn-context process pool whose workers end with the block (see the module
    docstring). Normal exit waits for the submitted jobs; any exception ends them at once.

    Args:
        workers: worker processes.
        initializer: run once in each worker (after the parent-death setup), with ``initargs``.
        initargs: the positional arguments of ``initializer`` (picklable: workers are spawned).
    """
    pool = ProcessPoolExecutor(
        workers,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(os.getpid(), initializer, tuple(initargs)),
    )
    with stop_on_signals():
        try:
            yield pool
        except BaseException:
            terminate_pool(pool)
            raise
        pool.shutdown(wait=True)


def available_cores() -> int:
    """The CPU cores this process may run on (its affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def worker_count(requested: int, jobs: int) -> int:
    """``requested`` workers (0: all available cores), at most one per job, at least one."""
    count = available_cores() if requested <= 0 else requested
    return max(1, min(count, jobs))


def run_jobs(
    fn: Callable[[J], R], jobs: Sequence[J], workers: int, desc: str, unit: str
) -> list[R]:
    """``[fn(job) for job in jobs]`` in completion order, over ``workers`` spawned processes."""
    results: list[R] = []
    with tqdm(total=len(jobs), desc=desc, unit=unit, dynamic_ncols=True) as progress:
        if workers <= 1:
            with stop_on_signals():  # SIGTERM unwinds like Ctrl-C: temporary files are removed
                for job in jobs:
                    results.append(fn(job))
                    progress.update()
        else:
            with process_pool(workers) as pool:
                for future in as_completed([pool.submit(fn, job) for job in jobs]):
                    results.append(future.result())
                    progress.update()
    return results
