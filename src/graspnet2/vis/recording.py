"""Opening .rrd recordings the same way everywhere (world frame z up, metres)."""

from __future__ import annotations

from pathlib import Path

import rerun as rr


def open_rrd(application_id: str, out_path: str | Path) -> rr.RecordingStream:
    """A recording stream saving to ``out_path`` (parents created), world declared z-up."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(out_path)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec
