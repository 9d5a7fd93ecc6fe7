"""Module boundaries of shared/STYLE.md, checked by importing each package afresh."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

FORBIDDEN = {
    "graspnet2.geometry": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh", "fcl"},
    "graspnet2.quality": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh", "fcl"},
    "graspnet2.objects": {"torch", "pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.planning": {"torch", "pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.nn": {"lightning", "hydra", "pybullet", "rerun"},
    "graspnet2.losses": {"lightning", "hydra", "pybullet", "rerun"},
    "graspnet2.data.schema": {"pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.geometry.camera": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh"},
}


@pytest.mark.parametrize("module", sorted(FORBIDDEN))
def test_module_does_not_import(module: str) -> None:
    code = (
        f"import importlib, json, sys; importlib.import_module({module!r}); "
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    assert not (FORBIDDEN[module] & loaded), f"{module} imports {FORBIDDEN[module] & loaded}"


def test_only_pipelines_instantiate_configs(repo_root) -> None:
    """Library code never calls hydra.utils.instantiate or receives a DictConfig."""
    offenders = []
    for path in (repo_root / "src" / "graspnet2").rglob("*.py"):
        if "pipelines" in path.parts:
            continue
        text = path.read_text()
        if "instantiate(" in text or "DictConfig" in text or "import hydra" in text:
            offenders.append(str(path.relative_to(repo_root)))
    assert not offenders


def test_only_sim_imports_pybullet(repo_root) -> None:
    offenders = []
    for path in (repo_root / "src" / "graspnet2").rglob("*.py"):
        if "sim" in path.relative_to(repo_root / "src" / "graspnet2").parts[:1]:
            continue
        for line in path.read_text().splitlines():
            stripped = line.strip()
            if (
                stripped.startswith(("import pybullet", "from pybullet"))
                and "pybullet_data" not in stripped
            ):
                offenders.append(f"{path.relative_to(repo_root)}: {stripped}")
    assert not offenders


def test_data_never_imports_pybullet() -> None:
    code = "import graspnet2.data, sys; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
