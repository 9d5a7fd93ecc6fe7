"""Atomic file writes: a reader sees the old file or the complete new one, never half of it."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


class OutputWriteError(OSError):
    """An output could not be written (full disk, no permission, a file where a folder is
    needed); the message names the path and the cause, and no partial file is left.
    """


@contextlib.contextmanager
def atomic_open(
    path: str | Path,
    mode: str = "wb",
    *,
    temp_path: str | Path | None = None,
    sync_dir: bool = False,
    encoding: str | None = None,
) -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success fsync it and rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched.

    Args:
        path: the destination.
        mode: a write mode of :func:`open`.
        temp_path: the temporary file (same folder as ``path``); default a fresh hidden
            ``.NAME.XXXX.tmp``. Writers whose leftovers are cleaned by name (the dataset's
            shards) give their own.
        sync_dir: also fsync the folder after the rename, so the rename survives a crash.
        encoding: of a text ``mode``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if temp_path is None:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        # mkstemp creates 0600 files; give the result the usual permissions (0666 minus umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        opened: IO[Any] = os.fdopen(fd, mode, encoding=encoding)
    else:
        tmp = str(temp_path)
        opened = open(tmp, mode, encoding=encoding)  # noqa: SIM115 (closed by the with below)
    try:
        with opened as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        if sync_dir:
            fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def fsync_dir(directory: str | Path) -> None:
    """Make a rename in ``directory`` durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_json(path: str | Path, data: Any, **dump_kwargs: Any) -> Path:
    """Write ``data`` as JSON atomically."""
    with atomic_open(path, "w") as handle:
        json.dump(data, handle, **dump_kwargs)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)
    return Path(path)


def ensure_writable_dir(path: str | Path, key: str) -> Path:
    """``path`` as a folder that exists and takes new files (created with its parents), checked
    before any work is done.

    Args:
        path: the output folder.
        key: its config key, for the message (``out``).

    Raises:
        OutputWriteError: ``path`` is a file, or cannot be created or written (the OS's reason).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputWriteError(f"{key}={path} is an existing file, not a folder: name a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise OutputWriteError(
            f"{key}={path} cannot be written: {exc.strerror or exc} ({exc.filename or path})"
        ) from exc
    return path
