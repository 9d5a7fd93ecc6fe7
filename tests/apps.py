"""Run an entry-point script (datagen/generate.py, predict.py, scripts/*.py) inside the test
process, as ``python SCRIPT ARGS`` would run it.

A subprocess would start an interpreter and import torch, Lightning and Hydra again (10-20 s
each on a small machine); in-process the same ``__main__`` code runs with the command line in
``sys.argv``, its exit status caught from ``SystemExit`` and its printed output captured. What a
run leaves behind in the process is put back: the working directory, the root logger's
handlers and level (Hydra's job logging adds its own), and Hydra's global state.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import logging
import os
import runpy
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType


@dataclass(frozen=True)
class AppResult:
    returncode: int
    stdout: str
    stderr: str


def run_app(script: str | Path, *args: str) -> AppResult:
    """Run ``script`` as ``__main__`` with ``args``; its exit status and captured output."""
    from hydra.core.global_hydra import GlobalHydra

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    argv, cwd = list(sys.argv), os.getcwd()
    out, err = io.StringIO(), io.StringIO()
    code = 0
    try:
        sys.argv = [str(script), *map(str, args)]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                runpy.run_path(str(script), run_name="__main__")
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if not isinstance(exc.code, int | None):
                    err.write(f"{exc.code}\n")
    finally:
        sys.argv = argv
        os.chdir(cwd)
        for handler in root.handlers[:]:
            if handler not in handlers:
                root.removeHandler(handler)
                handler.close()
        for handler in handlers:
            if handler not in root.handlers:
                root.addHandler(handler)
        root.setLevel(level)
        GlobalHydra.instance().clear()
    return AppResult(code, out.getvalue(), err.getvalue())


def load_script(script: str | Path) -> ModuleType:
    """A script under scripts/ (or any path) imported as a module, to test its functions
    without running its ``main``: ``load_script("top5_breakdown")``."""
    path = Path(script)
    if not path.suffix:
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{path}.py"
    spec = importlib.util.spec_from_file_location(path.stem, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
