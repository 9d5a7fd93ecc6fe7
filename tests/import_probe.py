"""Which top-level packages a module loads, each import in a fresh process, cheaply.

The boundary tests ask "does importing X load pybullet (or torch, lightning, ...)?". The honest
answer needs a process that has imported nothing of graspnet2, and starting one per question
costs an interpreter start plus torch's import (seconds each, most of the suite's time). Here a
probe server is started once per set of preloaded third-party packages; it imports them and then
forks one child per question, which imports the module and reports ``sys.modules``.

Preloading a package can hide nothing: a forbidden package is never preloaded (it would be
found loaded, not missed), and a server whose preload itself loads a forbidden package is not
used for that question (the question goes to a server without preload). A child forked from the
server imports the module exactly as a fresh interpreter would, except that the preloaded
packages are already in ``sys.modules`` -- and none of them is one the question forbids.

The servers live in the pytest process that asked: under pytest-xdist every worker would start
its own, so the tests that ask are marked ``@probe_group`` (one xdist group; ``--dist
loadgroup`` in pyproject's addopts sends a group to one worker) and each server starts once.
"""

from __future__ import annotations

import atexit
import json
import subprocess
import sys
from collections.abc import Iterable

import pytest

#: Marks a test that asks the probe: all of them run on one pytest-xdist worker.
probe_group = pytest.mark.xdist_group("import_probe")

#: Third-party packages worth preloading (the slow imports), in import order.
PRELOADABLE = ("numpy", "scipy", "trimesh", "torch")

_SERVER = r"""
import importlib, json, os, sys, traceback
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})), flush=True)
for line in sys.stdin:
    request = json.loads(line)
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_end)
        try:
            for module in request["modules"]:
                importlib.import_module(module)
            exec(request["code"], {})
            answer = {"loaded": sorted({m.split(".")[0] for m in sys.modules})}
        except BaseException:
            answer = {"error": traceback.format_exc()}
        with os.fdopen(write_end, "w") as out:
            out.write(json.dumps(answer))
        os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end) as answer:
        text = answer.read()
    os.waitpid(pid, 0)
    sys.stdout.write(text.replace("\n", " ") + "\n")
    sys.stdout.flush()
"""


class _Server:
    def __init__(self, preload: tuple[str, ...]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER, json.dumps(list(preload))],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.preloaded = set(json.loads(self._line()))

    def _line(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"import probe server died (exit {self.proc.wait()})")
        return line

    def ask(self, modules: list[str], code: str) -> dict:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"modules": modules, "code": code}) + "\n")
        self.proc.stdin.flush()
        return json.loads(self._line())

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


_servers: dict[tuple[str, ...], _Server] = {}


def _server(preload: tuple[str, ...]) -> _Server:
    if preload not in _servers:
        _servers[preload] = _Server(preload)
    return _servers[preload]


@atexit.register
def _close_servers() -> None:
    for server in _servers.values():
        server.close()


def packages_loaded_by(
    modules: str | Iterable[str], forbidden: Iterable[str], code: str = ""
) -> set[str]:
    """The top-level packages loaded after importing ``modules`` (then running ``code``) in a
    process that had imported none of graspnet2, at most the PRELOADABLE packages not in
    ``forbidden``. Raises AssertionError with the child's traceback if the import fails."""
    modules = [modules] if isinstance(modules, str) else list(modules)
    forbidden = set(forbidden)
    preload = tuple(p for p in PRELOADABLE if p not in forbidden)
    server = _server(preload)
    if server.preloaded & forbidden:  # the preload itself loads one: ask without preload
        server = _server(())
    answer = server.ask(modules, code)
    if "error" in answer:
        raise AssertionError(f"importing {modules} failed:\n{answer['error']}")
    return set(answer["loaded"])
