"""Shared fixtures: repository paths, the optional ../shared/ycb folder, tolerance helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# the `predictor` config group (conf/predict.yaml, conf/grasp_planner/network.yaml compose it)
import graspnet2.pipelines.predictor_node  # noqa: F401

REPO_ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config) -> None:
    """One torch thread in each pytest-xdist worker (`make test` runs two): torch's default of
    one intra-op thread per core would put workers x cores threads on the cores, spinning while
    they wait for each other."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        torch.set_num_threads(1)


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
