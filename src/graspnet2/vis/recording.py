"""Writing .rrd recordings the same way everywhere (world frame z up, metres), atomically.

A recording is logged to memory and written in one atomic step when the ``with`` block ends.
Streaming with ``RecordingStream.save`` instead hangs in ``flush`` when the disk is full
(rerun's writer thread retries the write forever) and leaves a cut file that a viewer opens
as if complete. Here a failed write raises :class:`OutputWriteError` naming the path and
the cause, and leaves no file at all.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import rerun as rr

from graspnet2.atomic import OutputWriteError, atomic_open


@contextlib.contextmanager
def rrd_file(application_id: str, out_path: str | Path) -> Iterator[rr.RecordingStream]:
    """A recording stream (world declared z-up) that becomes ``out_path`` when the block
    ends without an exception (parents created).

    Raises:
        OutputWriteError: the file cannot be written (the path and the OS's reason).
    """
    out_path = Path(out_path)
    rec = rr.RecordingStream(application_id)
    memory = rec.memory_recording()
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    yield rec
    data = memory.drain_as_bytes()
    try:
        with atomic_open(out_path, "wb") as handle:
            handle.write(data)
    except OSError as exc:
        raise OutputWriteError(
            f"cannot write the recording {out_path} ({len(data) / 1e6:.1f} MB): "
            f"{exc.strerror or exc}"
        ) from exc
