"""Module boundaries: the layer contract of pyproject.toml ([tool.importlinter], drawn in
docs/architecture.md) checked on the import statements of src/, and the third-party libraries
each low package may load, checked by importing it afresh."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.import_probe import packages_loaded_by, probe_group

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: `make lint` (import-linter) still checks the contract
    tomllib = None

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "src"


def layer_contract(pyproject: Path = REPO / "pyproject.toml") -> tuple[str, list[list[str]]]:
    """``(container, layers)`` of the import-linter layers contract, top layer first; each layer
    is its independent sibling packages."""
    if tomllib is None:
        pytest.skip("reading pyproject.toml needs Python 3.11 (tomllib)")
    config = tomllib.loads(pyproject.read_text())["tool"]["importlinter"]
    (contract,) = [c for c in config["contracts"] if c["type"] == "layers"]
    (container,) = contract["containers"]
    layers = [[name.strip() for name in layer.split("|")] for layer in contract["layers"]]
    return container, layers


def _module_name(path: Path, src: Path) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported_modules(path: Path, module: str) -> list[tuple[int, str]]:
    """Every module named by an import statement of the file (function-level, TYPE_CHECKING and
    relative imports included: they are dependencies all the same)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            if base.count(".") >= 1:
                found.append((node.lineno, base))
            else:  # ``from graspnet2 import eval``: the names are the packages
                found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return found


def layer_violations(src: Path, container: str, layers: list[list[str]]) -> list[str]:
    """The imports under ``src/<container>`` that go up the layers, or sideways between the
    independent packages of one layer, as ``file:line: importer -> imported`` lines. A
    top-level module or package missing from ``layers`` is a violation too (the contract is
    exhaustive: new code must be given a place)."""
    rank = {name: i for i, layer in enumerate(layers) for name in layer}
    violations = []

    def component(module: str) -> str | None:
        parts = module.split(".")
        if parts[0] != container or len(parts) < 2:
            return None
        return parts[1]

    for path in sorted((src / container).rglob("*.py")):
        module = _module_name(path, src)
        own = component(module)
        if own is None:
            continue
        if own not in rank:
            violations.append(f"{path.relative_to(src)}: {container}.{own} is in no layer")
            continue
        for line, imported in _imported_modules(path, module):
            other = component(imported)
            if other is None or other == own or other not in rank:
                continue
            if rank[other] < rank[own]:
                why = "upward"
            elif rank[other] == rank[own]:
                why = "between independent packages of one layer"
            else:
                continue
            violations.append(f"{path.relative_to(src)}:{line}: {module} -> {imported} ({why})")
    return sorted(set(violations))


def test_layers_are_kept() -> None:
    container, layers = layer_contract()
    assert not layer_violations(SRC, container, layers)


def test_every_package_has_a_layer() -> None:
    container, layers = layer_contract()
    listed = {name for layer in layers for name in layer}
    present = {
        p.stem if p.is_file() else p.name
        for p in (SRC / container).iterdir()
        if (p.suffix == ".py" and p.stem != "__init__") or (p / "__init__.py").is_file()
    }
    assert present == listed


def _fake_tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """A copy of the real package's layout (every package an empty ``__init__.py``) with
    ``files`` (path under src -> source) added."""
    src = tmp_path / "src"
    container, layers = layer_contract()
    for name in (n for layer in layers for n in layer):
        (src / container / name).mkdir(parents=True)
        (src / container / name / "__init__.py").write_text("")
    (src / container / "__init__.py").write_text("")
    for rel, text in files.items():
        (src / rel).write_text(text)
    return src


@pytest.mark.parametrize(
    ("rel", "source", "expected"),
    [
        # eval/clutter.py used to take its worker count from the pipelines
        (
            "graspnet2/eval/clutter.py",
            "from graspnet2.pipelines import evaluate\n",
            "graspnet2.eval.clutter -> graspnet2.pipelines (upward)",
        ),
        # a function-level import counts as well
        (
            "graspnet2/lit/module.py",
            "def f():\n    from graspnet2.eval import grasp_check\n",
            "graspnet2.lit.module -> graspnet2.eval (upward)",
        ),
        (
            "graspnet2/nn/heads.py",
            "from graspnet2 import lit\n",
            "graspnet2.nn.heads -> graspnet2.lit (upward)",
        ),
        (
            "graspnet2/geometry/frames.py",
            "from ..inference import predictor\n",
            "graspnet2.geometry.frames -> graspnet2.inference (upward)",
        ),
        (
            "graspnet2/eval/plots.py",
            "import graspnet2.vis.plots\n",
            "graspnet2.eval.plots -> graspnet2.vis.plots (between independent packages",
        ),
    ],
)
def test_contract_check_catches_an_injected_import(tmp_path, rel, source, expected) -> None:
    container, layers = layer_contract()
    src = _fake_tree(tmp_path, {rel: source})
    violations = layer_violations(src, container, layers)
    assert len(violations) == 1 and expected in violations[0], violations


def test_contract_check_accepts_downward_imports(tmp_path) -> None:
    container, layers = layer_contract()
    src = _fake_tree(
        tmp_path,
        {
            "graspnet2/pipelines/run.py": "from graspnet2.eval import rahp\nimport graspnet2.nn\n",
            "graspnet2/eval/rahp.py": "from . import x\nfrom graspnet2.geometry import GraspSet\n",
        },
    )
    assert layer_violations(src, container, layers) == []


def test_contract_check_wants_a_layer_for_new_packages(tmp_path) -> None:
    container, layers = layer_contract()
    src = _fake_tree(tmp_path, {})
    (src / container / "robots").mkdir()
    (src / container / "robots" / "__init__.py").write_text("import graspnet2.geometry\n")
    assert layer_violations(src, container, layers) == [
        f"{container}/robots/__init__.py: {container}.robots is in no layer"
    ]


FORBIDDEN = {
    "graspnet2.geometry": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh", "fcl"},
    "graspnet2.quality": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh", "fcl"},
    "graspnet2.objects": {"torch", "pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.labelling": {"torch", "pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.nn": {"lightning", "hydra", "pybullet", "rerun"},
    "graspnet2.losses": {"lightning", "hydra", "pybullet", "rerun"},
    "graspnet2.data.schema": {"pybullet", "lightning", "hydra", "rerun"},
    "graspnet2.geometry.camera": {"torch", "pybullet", "lightning", "hydra", "rerun", "trimesh"},
}


@probe_group
@pytest.mark.parametrize("module", sorted(FORBIDDEN))
def test_module_does_not_import(module: str) -> None:
    loaded = packages_loaded_by(module, FORBIDDEN[module])
    assert not (FORBIDDEN[module] & loaded), f"{module} imports {FORBIDDEN[module] & loaded}"


@probe_group
def test_the_import_probe_sees_what_a_module_loads() -> None:
    """The probe finds a forbidden package that the module imports (it is never preloaded).
    (torch is forbidden with trimesh so that the question goes to the numpy/scipy server that
    the geometry questions start anyway, not to a server of its own.)"""
    assert "trimesh" in packages_loaded_by("graspnet2.objects", {"trimesh", "torch"})
    assert "pybullet" in packages_loaded_by("graspnet2.sim", {"pybullet"})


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


def test_only_vis_plots_imports_matplotlib(repo_root) -> None:
    """Every figure is drawn in one place (graspnet2.vis.plots)."""
    package = repo_root / "src" / "graspnet2"
    offenders = [
        f"{path.relative_to(package)}:{line}: {name}"
        for path in sorted(package.rglob("*.py"))
        if path.relative_to(package).parts[:2] != ("vis", "plots")
        for line, name in _imported_modules(path, _module_name(path, package.parent))
        if name.split(".")[0] in ("matplotlib", "mpl_toolkits")
    ]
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


@probe_group
def test_data_never_imports_pybullet() -> None:
    assert "pybullet" not in packages_loaded_by("graspnet2.data", {"pybullet"})
