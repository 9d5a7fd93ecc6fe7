"""One place that opens PyBullet physics clients (never the global client)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

import pybullet
from pybullet_utils.bullet_client import BulletClient


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null: PyBullet's C code prints ``argv[0]=`` on every
    connect, thousands of lines in a data-generation run, straight past Python's sys.stdout.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # pytest capture, notebooks: nothing to hide
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def direct_client() -> BulletClient:
    """A headless (DIRECT) physics client of its own, opened without console noise."""
    with _stdout_silenced():
        return BulletClient(connection_mode=pybullet.DIRECT)
