"""Importing a script that stands beside another one, by its file path.

The scripts under ``scripts/`` are not a package, and some reuse a sibling's functions
(``rotation_study.py`` and ``symmetry_study.py`` read checkpoints as ``top5_breakdown.py``
does). Running ``python scripts/x.py`` puts ``scripts/`` on ``sys.path``, but loading a script
from a test does not, and editing ``sys.path`` leaks into everything imported later; so a
sibling is imported from its path under a name of its own.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType


def load_sibling(script: str | Path, name: str) -> ModuleType:
    """The module of ``NAME.py`` in the folder of ``script`` (pass ``__file__``).

    Raises:
        FileNotFoundError: no such sibling.
    """
    path = Path(script).resolve().with_name(f"{name}.py")
    if not path.is_file():
        raise FileNotFoundError(f"no script {path.name} beside {Path(script).name}")
    spec = importlib.util.spec_from_file_location(f"graspnet2_scripts_{name}", path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
