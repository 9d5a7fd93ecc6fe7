"""RAHP's test scenes on a fresh clone: generate a small labelled test set when none exists.

``evaluate.py tasks=[rahp]`` needs labelled test scenes (``datagen/generate.py stage=scenes``).
When none of ``rahp.datasets`` holds one and ``rahp.generate_if_missing.enabled``, the
data-generation app makes one at ``rahp.generate_if_missing.dataset_dir`` (stage=objects, then
stage=scenes, with its ``overrides``: by default a few novel random_urdfs objects, which ship
with pybullet, and every scene in the test split), once: the next run finds it there. Nothing
is trained and nothing is downloaded.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path
from typing import Any

from graspnet2.pipelines.config import ConfigError, to_container
from graspnet2.pipelines.datagen_scenes import unverifiable_dataset
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.workers import stop_on_signals

log = logging.getLogger(__name__)


def is_dataset(root: Path) -> bool:
    """Whether ``root`` holds a finished scene dataset (its ``_done/settings.json``)."""
    return (Path(root) / "_done" / "settings.json").is_file()


def dataset_roots(entries: Any) -> list[Path]:
    """The roots named by ``rahp.datasets`` entries (paths or ``{root: ...}`` mappings)."""
    out = []
    for entry in to_container(entries) or []:
        out.append(Path(entry["root"] if isinstance(entry, dict) else entry))
    return out


def generation_commands(gen: Any, output_dir: str | Path) -> list[list[str]]:
    """The two datagen commands (objects, then scenes) that make ``gen.dataset_dir``."""
    values = dict(to_container(gen) or {})
    target = values.get("dataset_dir")
    if not target:
        raise ConfigError("rahp.generate_if_missing.dataset_dir is required")
    script = CONFIG_DIR.parent / "datagen" / "generate.py"
    common = [
        f"paths.output_dir={output_dir}",
        f"run_name={values.get('run_name') or 'rahp_quick'}",
        *[str(o) for o in values.get("overrides") or []],
    ]
    objects = [sys.executable, str(script), "stage=objects", *common]
    objects = [c for c in objects if not c.startswith(("num_scenes=", "dataset_dir="))]
    scenes = [sys.executable, str(script), "stage=scenes", *common, f"dataset_dir={target}"]
    return [objects, scenes]


def ensure_rahp_dataset(rcfg: Any, output_dir: str | Path) -> list[Path]:
    """The dataset roots RAHP evaluates: those of ``rahp.datasets`` that exist, else the
    generated fallback (made now when missing and enabled).

    Raises:
        ConfigError: nothing to evaluate and generation is off (naming what was looked for).
    """
    roots = dataset_roots(rcfg.datasets)
    for r in roots:
        problem = unverifiable_dataset(r)
        if problem is not None:  # named by the user: never replaced by another dataset
            raise ConfigError(f"rahp.datasets: {problem}")
    found = [r for r in roots if is_dataset(r)]
    if found:
        for r in roots:
            if r not in found:
                log.warning("rahp: skipping %s (no generated dataset there)", r)
        return found
    gen = rcfg.get("generate_if_missing") or {}
    target = gen.get("dataset_dir") if gen else None
    if target and is_dataset(Path(target)):
        log.info("rahp: no dataset in rahp.datasets; using the generated %s", target)
        return [Path(target)]
    if not gen or not gen.get("enabled"):
        raise ConfigError(
            f"rahp: none of rahp.datasets ({[str(r) for r in roots]}) holds a generated dataset; "
            "generate one (datagen/generate.py stage=objects, then stage=scenes), set "
            "rahp.generate_if_missing.enabled=true to make a small one on the fly, or set "
            "tasks=[clutter]"
        )
    if not target:  # before any work (generation_commands says the same to its callers)
        raise ConfigError("rahp.generate_if_missing.dataset_dir is required")
    log.warning(
        "rahp: none of %s holds a dataset: generating a small test set at %s (once)",
        [str(r) for r in roots],
        target,
    )
    for cmd in generation_commands(gen, output_dir):
        log.info("rahp: %s", " ".join(cmd[1:]))
        with stop_on_signals():
            subprocess.run(cmd, check=True)
    if not is_dataset(Path(target)):
        raise ConfigError(f"rahp: generation finished but {target} holds no dataset")
    return [Path(target)]


# ------------------------------------------------------------------ the check's settings
_CHECK_SECTIONS = ("collision", "contacts", "quality")


def apply_check_overrides(config: Any, overrides: Any) -> Any:
    """The labelling's :class:`GraspCheckConfig` with ``rahp.check`` overrides applied.

    ``overrides`` maps a section (``collision``, ``contacts``, ``quality``) to field values,
    or sets a top-level field (``closing``, ``closing_margin_m``, ``torque_scale``); e.g.
    ``{quality: {mu: 0.5}, contacts: {pad_tolerance_m: 0.003}}`` judges with the simulator's
    pad friction and compliant pads (docs/evaluation.md, the agreement study).

    Raises:
        ConfigError: an unknown section or field.
    """
    import dataclasses

    values = dict(to_container(overrides) or {})
    if not values:
        return config
    changes: dict[str, Any] = {}
    for key, value in values.items():
        if key in _CHECK_SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"rahp.check.{key} must be a mapping, got {value!r}")
            section = getattr(config, key)
            known = {f.name for f in dataclasses.fields(section)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ConfigError(
                    f"rahp.check.{key}: unknown field(s) {unknown}; valid: {sorted(known)}"
                )
            changes[key] = dataclasses.replace(section, **value)
        elif key in {f.name for f in dataclasses.fields(config)}:
            changes[key] = value
        else:
            raise ConfigError(
                f"rahp.check: unknown key {key!r}; valid: {list(_CHECK_SECTIONS)} or a field of "
                "GraspCheckConfig"
            )
    try:
        return dataclasses.replace(config, **changes)
    except Exception as exc:  # noqa: BLE001 (the config's own validation errors)
        raise ConfigError(f"rahp.check: {exc}") from exc


def records_name(name: str, overrides: Any) -> str:
    """The per-view records file stem of a dataset: the dataset's name, plus a short hash of
    the ``rahp.check`` overrides when there are any (records of different checks never mix).
    """
    import hashlib
    import json

    values = to_container(overrides) or {}
    if not values:
        return name
    digest = hashlib.sha1(json.dumps(values, sort_keys=True).encode()).hexdigest()[:8]
    return f"{name}-check{digest}"


# ------------------------------------------------------------------ the judge
JUDGES = ("analytic", "sim")


def rahp_judge(rcfg: Any, builder: Any, config: Any, name: str) -> tuple[Any, Any, str]:
    """What judges RAHP's grasps: ``rahp.judge`` = ``analytic`` (the labels' check with the
    ``rahp.check`` overrides) or ``sim`` (simulated execution in the view's scene,
    :class:`graspnet2.eval.judges.simulated.SimulatedCheck`, with ``rahp.sim``'s settings).

    Returns:
        ``(judge, config, stem)``: the judge (None: the analytic check of ``builder``), the
        RAHP config (under ``sim`` at most ``rahp.sim.max_grasps`` grasps per view, the most
        confident, are judged) and the per-view records' file stem (each judge and check its
        own file).

    Raises:
        ConfigError: an unknown judge or ``rahp.sim`` field.
    """
    import dataclasses

    from graspnet2.pipelines.config import to_dataclass

    judge = str(rcfg.get("judge") or "analytic")
    if judge not in JUDGES:
        raise ConfigError(f"rahp.judge={judge!r}: must be one of {list(JUDGES)}")
    if judge == "analytic":
        return None, config, records_name(name, rcfg.get("check"))
    from graspnet2.eval.judges.simulated import SimulatedCheck
    from graspnet2.sim.trial import TrialConfig

    values = dict(to_container(rcfg.get("sim")) or {})
    unknown = sorted(set(values) - {"max_grasps", "trial"})
    if unknown:
        raise ConfigError(f"rahp.sim: unknown key(s) {unknown}; valid: ['max_grasps', 'trial']")
    max_grasps = values.get("max_grasps")
    if max_grasps is not None:
        if isinstance(max_grasps, bool) or not isinstance(max_grasps, int) or max_grasps < 1:
            raise ConfigError(f"rahp.sim.max_grasps={max_grasps!r}: expected an integer >= 1")
        if config.max_grasps is None or config.max_grasps > max_grasps:
            config = dataclasses.replace(config, max_grasps=max_grasps)
    trial_values = values.get("trial") or {}
    trial = to_dataclass(TrialConfig, trial_values, "rahp.sim.trial")
    stem = records_name(f"{name}-sim", trial_values)
    return SimulatedCheck(builder, trial), config, stem
