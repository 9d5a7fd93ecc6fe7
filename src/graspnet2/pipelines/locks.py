"""One process per piece of work: a lock file per output folder and shard.

Two ``datagen/generate.py`` processes started on the same run_name (a second terminal, a
re-submitted cluster job) would both do all the work: the result is the same, the cost
doubled. The second one is refused instead, with the holder's pid and start time. Shards of a
multirun (``shard.index`` / ``shard.count``) take different locks and run side by side. The
lock is an ``flock`` on a file in the output folder: the kernel releases it when the holder
exits, however it ends, so a killed run never leaves a stale lock behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

from graspnet2.exceptions import Graspnet2Error


class RunLockedError(Graspnet2Error, RuntimeError):
    """Another process holds the lock of this output folder and shard."""


@contextlib.contextmanager
def run_lock(folder: str | Path, what: str, shard: tuple[int, int] = (0, 1)) -> Iterator[Path]:
    """Hold the lock of ``folder`` (and shard) for the ``with`` block.

    Args:
        folder: the output folder (created).
        what: the work, for the message ("planning objects", "generating scenes").
        shard: (index, count) of this job.

    Raises:
        RunLockedError: another live process holds it (its pid and start time named).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f".lock-shard{shard[0]}of{shard[1]}"
    handle = open(path, "a+")  # noqa: SIM115 (held open for the block: the lock lives with it)
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            try:
                holder = json.loads(handle.read() or "{}")
            except ValueError:
                holder = {}
            since = holder.get("started")
            raise RunLockedError(
                f"another process (pid {holder.get('pid', '?')}, started "
                f"{time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(since)) if since else '?'}) "
                f"is {what} in {folder} (shard {shard[0]} of {shard[1]}): doing it twice only "
                "doubles the work. Wait for it to finish (then rerun to resume), stop it, or "
                "use another run_name"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(json.dumps({"pid": os.getpid(), "started": time.time(), "what": what}))
        handle.flush()
        yield path
    finally:
        handle.close()  # releases the lock
