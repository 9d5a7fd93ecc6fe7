"""Shared fixtures: repository paths, the optional ../shared/ycb folder, tolerance helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _is_xdist_controller(config: pytest.Config) -> bool:
    """The process that only hands tests to the pytest-xdist workers and runs none itself."""
    return bool(getattr(config.option, "numprocesses", None)) and not os.environ.get(
        "PYTEST_XDIST_WORKER"
    )


def pytest_configure(config: pytest.Config) -> None:
    """In the processes that run tests: register the `predictor` config group (conf/predict.yaml
    and conf/grasp_planner/network.yaml compose it) and use one torch thread per xdist worker.

    The xdist controller does neither: it runs no test, and the group's import (torch, about
    4 s) would delay the start of every worker. torch's default of one intra-op thread per core
    would put workers x cores threads on the cores, spinning while they wait for each other."""
    if _is_xdist_controller(config):
        return
    import graspnet2.pipelines.predictor_node  # noqa: F401

    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        torch.set_num_threads(1)


def pytest_collection_finish(session: pytest.Session) -> None:
    """Spend less time in Python's cyclic garbage collector while the tests run.

    After collection a test process holds millions of long-lived objects (torch, Lightning,
    scipy, the test modules), and every full collection walks them all; Hydra composes and
    Lightning fits allocate containers fast enough to trigger collections all the time.
    Freezing what collection loaded moves it out of the collector's sight, and larger
    thresholds collect less often: garbage is still collected, about 2 s less per worker
    spent on it."""
    import gc

    gc.collect()
    gc.freeze()
    gc.set_threshold(20_000, 20, 20)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Keep the tests of a module that share a module-scoped fixture on one xdist worker.

    Under ``--dist loadgroup`` ungrouped tests are spread one by one, so a module fixture (a
    planned object, a generated dataset: seconds each) would be built again on every worker
    that runs one of its tests. Grouping by module builds it once. pytest-xdist reads the marks
    when collection finishes; tryfirst keeps the marks ahead of any plugin that reads them in
    this hook. An explicit ``xdist_group`` mark is left as it is."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        if any(defs[-1].scope == "module" for defs in info.name2fixturedefs.values() if defs):
            item.add_marker(pytest.mark.xdist_group(f"module:{item.module.__name__}"))


YCB_ROOT = REPO_ROOT.parent / "shared" / "ycb"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    """The optional YCB folder next to the repository; tests using it skip when absent."""
    if not (YCB_ROOT / "meshes").is_dir():
        pytest.skip(f"YCB meshes not found at {YCB_ROOT}")
    return YCB_ROOT


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (3, 3)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
