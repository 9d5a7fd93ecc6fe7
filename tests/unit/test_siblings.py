"""graspnet2.siblings.load_sibling: a script's neighbour imported by path, sys.path untouched."""

from __future__ import annotations

import sys

import pytest

from graspnet2.siblings import load_sibling


def test_a_sibling_is_imported_from_its_path_without_editing_sys_path(tmp_path) -> None:
    (tmp_path / "helper_script.py").write_text("VALUE = 41 + 1\n")
    (tmp_path / "main_script.py").write_text("")
    before = list(sys.path)
    module = load_sibling(tmp_path / "main_script.py", "helper_script")
    assert module.VALUE == 42
    assert sys.path == before
    assert "helper_script" not in sys.modules  # under a name of its own, not the bare one


def test_a_missing_sibling_is_named(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="no script absent.py beside main.py"):
        load_sibling(tmp_path / "main.py", "absent")
