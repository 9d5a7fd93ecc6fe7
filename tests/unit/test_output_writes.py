"""Outputs are written whole or not at all, and a failed write names the path and the cause
(full disk, a file where a folder is needed)."""

from __future__ import annotations

import errno

import numpy as np
import pytest

from graspnet2.atomic import OutputWriteError, ensure_writable_dir
from graspnet2.vis.plots.canvas import new_figure, save_figure
from graspnet2.vis.recording import rrd_file


def test_a_recording_is_written_when_its_block_ends(tmp_path) -> None:
    import rerun as rr

    path = tmp_path / "deep" / "r.rrd"
    with rrd_file("t", path) as rec:
        rec.log("p", rr.Points3D(np.zeros((3, 3))))
        assert not path.exists()  # nothing on disk until the block ends
    assert path.stat().st_size > 0
    with pytest.raises(RuntimeError), rrd_file("t", tmp_path / "failed.rrd"):
        raise RuntimeError("the logging failed")
    assert not (tmp_path / "failed.rrd").exists()


def _no_space(monkeypatch, module) -> None:
    def full(path, mode="wb", **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(module, "atomic_open", full)


def test_a_full_disk_is_named_for_recordings_and_figures(tmp_path, monkeypatch) -> None:
    import graspnet2.vis.plots.canvas as canvas
    import graspnet2.vis.recording as recording

    _no_space(monkeypatch, recording)
    with (
        pytest.raises(OutputWriteError, match=r"r\.rrd .*No space left on device"),
        rrd_file("t", tmp_path / "r.rrd"),
    ):
        pass
    _no_space(monkeypatch, canvas)
    with pytest.raises(OutputWriteError, match=r"f\.png: No space left on device"):
        save_figure(new_figure(), tmp_path / "f.png")
    assert list(tmp_path.iterdir()) == []


def test_a_figure_is_a_complete_png(tmp_path) -> None:
    path = save_figure(new_figure(figsize=(2, 2)), tmp_path / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_output_folder_that_cannot_be_one_is_named(tmp_path) -> None:
    a_file = tmp_path / "f"
    a_file.write_text("x")
    with pytest.raises(OutputWriteError, match=r"out=.*f is an existing file, not a folder"):
        ensure_writable_dir(a_file, "out")
    with pytest.raises(OutputWriteError, match=r"out=.*cannot be written: Not a directory"):
        ensure_writable_dir(a_file / "sub", "out")
    assert ensure_writable_dir(tmp_path / "new" / "dir", "out").is_dir()
