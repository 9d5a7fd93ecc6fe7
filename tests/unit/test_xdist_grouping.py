"""The suite's own scheduling under pytest-xdist (`make test` runs two workers).

Tests that share a module-scoped fixture are grouped by module (tests/conftest.py), and
``--dist loadgroup`` must then keep a group on one worker. pytest-xdist 3.8 under pytest 9.2
dropped the groups without a word, and every module fixture was built once per worker.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def shared() -> object:
    return object()


def test_a_module_fixture_groups_its_module(shared, request) -> None:
    mark = request.node.get_closest_marker("xdist_group")
    assert mark is not None and mark.args[0] == f"module:{__name__}"


def test_a_test_without_one_is_not_grouped(request) -> None:
    assert request.node.get_closest_marker("xdist_group") is None


def test_loadgroup_keeps_a_group_on_one_worker(tmp_path: Path) -> None:
    """The installed pytest and pytest-xdist, on a bare project: 2 workers, two groups of 6
    tests that sleep a little (so that both workers take work while the groups are handed
    out), and a few ungrouped ones."""
    (tmp_path / "test_groups.py").write_text(
        "import time, pytest\n"
        "@pytest.mark.xdist_group('a')\n"
        "@pytest.mark.parametrize('i', range(6))\n"
        "def test_a(i): time.sleep(0.02)\n"
        "@pytest.mark.xdist_group('b')\n"
        "@pytest.mark.parametrize('i', range(6))\n"
        "def test_b(i): time.sleep(0.02)\n"
        "@pytest.mark.parametrize('i', range(4))\n"
        "def test_free(i): time.sleep(0.02)\n"
    )
    (tmp_path / "pytest.ini").write_text("[pytest]\n")  # not this repository's addopts
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "--disable-plugin-autoload",
            "-p",
            "xdist.plugin",
            "-p",
            "no:cacheprovider",
            "-v",
            "-n",
            "2",
            "--dist",
            "loadgroup",
            "test_groups.py",
        ],  # fmt: skip
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    workers: dict[str, set[str]] = {"a": set(), "b": set()}
    for worker, group in re.findall(r"\[(gw\d)\] .*PASSED \S+::test_([ab])\[", out.stdout):
        workers[group].add(worker)
    assert all(len(w) == 1 for w in workers.values()), workers
    assert out.stdout.count("PASSED") == 16
