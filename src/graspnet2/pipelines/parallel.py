"""Local parallelism for pipelines: a process pool over independent jobs, with a progress bar.

Across machines, pipelines split their jobs by ``shard.index/shard.count`` and a Hydra launcher
runs the shards; this module only spreads one job list over this machine's cores. The workers
end with the run: on SIGTERM / SIGHUP / Ctrl-C and when the parent is killed
(:mod:`graspnet2.workers`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from typing import TypeVar

from tqdm import tqdm

from graspnet2.workers import process_pool, stop_on_signals

J = TypeVar("J")
R = TypeVar("R")


def available_cores() -> int:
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
