"""One datagen process per output folder and shard: a second is refused, naming the first."""

from __future__ import annotations

import multiprocessing as mp
import os

import pytest

from graspnet2.pipelines.locks import RunLockedError, run_lock


def _hold(folder, ready, release) -> None:
    with run_lock(folder, "planning objects"):
        ready.set()
        release.wait(30)


def test_a_second_process_on_the_same_folder_is_refused_naming_the_first(tmp_path) -> None:
    ctx = mp.get_context("fork")
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(tmp_path, ready, release))
    holder.start()
    try:
        assert ready.wait(30)
        with (
            pytest.raises(RunLockedError, match=rf"pid {holder.pid}.*planning objects.*run_name"),
            run_lock(tmp_path, "planning objects"),
        ):
            pass
        # another shard of a multirun is not blocked
        with run_lock(tmp_path, "planning objects", (1, 2)):
            pass
    finally:
        release.set()
        holder.join(30)
    # released when the holder exits, however it ended: no stale lock
    with run_lock(tmp_path, "planning objects") as path:
        assert path.is_file() and str(os.getpid()) in path.read_text()


def test_a_killed_holder_leaves_no_stale_lock(tmp_path) -> None:
    ctx = mp.get_context("fork")
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(tmp_path, ready, release))
    holder.start()
    assert ready.wait(30)
    holder.kill()
    holder.join(30)
    with run_lock(tmp_path, "planning objects"):
        pass
