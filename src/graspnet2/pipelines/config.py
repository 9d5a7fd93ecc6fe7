"""Checking composed configs and turning their nodes into typed dataclasses, with clear errors.

:func:`validate_config` runs first in every pipeline's ``run(cfg)``, before any work: a key
that no config file defines (``+num_scene=5``), a value of the wrong type
(``trainer.max_epochs=abc``) or a keyword that an instantiated class does not take is a
:class:`ConfigError` naming the key, instead of being ignored or ending in a traceback from
deep inside a library.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from typing import Any, TypeVar

from omegaconf import DictConfig, ListConfig, OmegaConf

from graspnet2.devices import device_problem
from graspnet2.exceptions import Graspnet2Error
from graspnet2.pipelines.reference_config import reference_config
from graspnet2.pipelines.settings_diff import describe_changes
from graspnet2.plain import build, suggest
from graspnet2.typecheck import dataclass_in, describe_type, type_hints, value_matches

T = TypeVar("T")


class ConfigError(Graspnet2Error, ValueError):
    """A configuration value or key is wrong."""


def to_container(node: Any) -> Any:
    """A resolved plain-Python copy of a config node (dicts, lists, scalars); plain values as
    they are.
    """
    if not type(node).__module__.startswith("omegaconf"):
        return node
    return OmegaConf.to_container(node, resolve=True)


def to_dataclass(cls: type[T], node: Any, where: str = "") -> T:
    """Build dataclass ``cls`` from a config node (:func:`graspnet2.plain.build`).

    Raises:
        ConfigError: on a key the dataclass does not have (listing the valid ones) or a value
            the dataclass rejects.
    """
    return build(cls, to_container(node), where or cls.__name__, ConfigError)


def instantiate_node(node: Any, where: str, given: dict[str, Any] | None = None) -> Any:
    """The object of a ``_target_`` node (``functools.partial`` of it with ``_partial_: true``).

    The node is checked first (:func:`check_values`: an unknown key is named with the keys the
    target takes). A plain mapping given for a parameter annotated with a dataclass
    (``gripper: GripperSpec``, ``scene_grasps: SceneGraspConfig | None``) becomes that dataclass
    (:func:`to_dataclass`), so the target receives typed objects, never a config node;
    ``given`` supplies keyword values prepared by the caller (they bypass Hydra). A partial of a
    top-level class or classmethod with such values is picklable (built in worker processes).

    Raises:
        ConfigError: no ``_target_``, one that cannot be imported, an unknown key or a value of
            the wrong type, named as ``where.key``.
    """
    import functools

    from hydra.utils import instantiate

    values = dict(to_container(node) or {})
    target = values.get("_target_")
    if not target:
        raise ConfigError(f"{where}: a node that builds an object needs a _target_, got {values}")
    obj = _import_target(str(target), where)
    typed = typed_arguments(obj, values, where, given)
    rest = {k: v for k, v in values.items() if k not in typed}
    made = instantiate(rest, _partial_=True, _convert_="all")
    made = functools.partial(made.func, *made.args, **made.keywords, **typed)
    return made if values.get("_partial_") else made()


def typed_arguments(
    target: Any, values: dict[str, Any], where: str, given: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Check the keyword values of a ``_target_`` node for ``target`` (:func:`check_values`)
    and return those that become typed objects: ``given`` (the caller's) and the mappings for
    dataclass-annotated parameters, as those dataclasses (:func:`to_dataclass`). Hydra-free
    (pipelines/plain.py uses it too).
    """
    plain = {k: v for k, v in values.items() if k not in _HYDRA_KEYS}
    name = str(values.get("_target_") or "") or None
    check_values(target, {k: v for k, v in plain.items() if k not in (given or {})}, where, name)
    hints = type_hints(target)
    typed = dict(given or {})
    for key, value in plain.items():
        cls = dataclass_in(hints.get(key))
        own = isinstance(value, dict) and "_target_" in value  # Hydra's to build, its own check
        if key not in typed and cls is not None and isinstance(value, dict) and not own:
            typed[key] = to_dataclass(cls, value, f"{where}.{key}")
    return typed


def _import_target(target: str, where: str) -> Any:
    from hydra.utils import get_object

    try:
        return get_object(target)
    except Exception as exc:  # noqa: BLE001 (ImportError, AttributeError, ValueError)
        raise ConfigError(f"{where}._target_={target!r} cannot be imported: {exc}") from exc


# ------------------------------------------------------------------------------ validation
#: Keys of an instantiated node that Hydra consumes itself.
_HYDRA_KEYS = frozenset({"_target_", "_partial_", "_convert_", "_recursive_", "_args_"})


def validate_config(cfg: DictConfig) -> None:
    """Check a composed config before a pipeline uses it.

    * every key added on the command line with ``+key=value`` / ``++key=value`` must be one
      that some config file defines, or sit in a node that takes free keys: an instantiated
      node (``_target_``: its class checks its keywords, below) or an empty mapping meant
      for additions (``clutter.world``, ``rahp.config``);
    * every value set on the command line must be of the kind of the value the config files
      give that key (an integer for ``num_scenes: 20``, true/false for ``overwrite: false``);
    * every instantiated node (``_target_``) is checked against its class's signature:
      unknown keywords, and values whose type contradicts the annotation.

    The first two need the Hydra app's overrides: a config from the compose API skips them
    (:func:`check_overrides` takes them explicitly).

    Raises:
        ConfigError: naming the key, the value and what was expected.
    """
    check_overrides(cfg)
    check_instantiated_nodes(cfg)


def check_overrides(
    cfg: DictConfig,
    overrides: list[str] | None = None,
    config_name: str | None = None,
    groups: set[str] | None = None,
) -> None:
    """Check command-line overrides against what the config files define (validate_config).

    The reference is the config composed with the config-group choices only
    (``model=tiny``, ``+experiment=quickstart``): a key it lacks was added by hand, and the
    value it holds for a key says what kind of value that key takes.

    Args:
        cfg: the composed config.
        overrides: the command-line overrides; by default the running Hydra app's (nothing is
            checked outside one, or without ``config_name``).
        config_name: the primary config they were composed with (default: the app's).
        groups: config group names; by default the app's, else the folders of conf/.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if overrides is None:
        if not HydraConfig.initialized():
            return
        hydra_cfg = HydraConfig.get()
        overrides = list(hydra_cfg.overrides.task)
        groups = set(hydra_cfg.runtime.choices)
        config_name = hydra_cfg.job.config_name
    if groups is None:
        from graspnet2.pipelines.paths import CONFIG_DIR

        groups = {p.name for p in CONFIG_DIR.iterdir() if p.is_dir()}
    parsed = OverridesParser.create().parse_overrides(overrides)

    def is_group(o: Any) -> bool:
        return "/" in o.key_or_group or o.key_or_group in groups

    keys = [
        o
        for o in parsed
        if o.package is None
        and not is_group(o)
        and not o.is_delete()
        and o.key_or_group.split(".")[0] != "hydra"
    ]
    if not keys:
        return
    group_lines = [o.input_line for o in parsed if is_group(o) and o.input_line is not None]
    reference = reference_config(config_name, group_lines)
    if reference is None:
        return
    for override in keys:
        if override.is_add() or override.is_force_add():
            line = override.input_line or override.key_or_group
            _check_added_key(cfg, reference, override.key_or_group, line)
        if not override.is_add():
            _check_value_kind(cfg, reference, override.key_or_group)


def _check_value_kind(cfg: DictConfig, reference: DictConfig, key: str) -> None:
    try:
        default = to_container(OmegaConf.select(reference, key, default=None))
        value = to_container(OmegaConf.select(cfg, key, default=None))
    except Exception:  # noqa: BLE001 (an interpolation only the app resolves)
        return
    # a new key (checked above) or a null says nothing of what it takes; names and paths take
    # numbers too (run_name=2024), not lists
    if (
        default is None
        or value is None
        or (isinstance(default, str) and not isinstance(value, list | dict))
    ):
        return
    if not value_matches(value, type(default)):
        hint = describe_type(type(default))
        raise ConfigError(f"{key}={value!r}: expected {hint} (default: {default!r})")


def _check_added_key(cfg: DictConfig, reference: DictConfig, key: str, line: str) -> None:
    parts = key.split(".")
    for depth in range(len(parts)):
        prefix = ".".join(parts[: depth + 1])
        if OmegaConf.select(reference, prefix, default=_MISSING) is not _MISSING:
            continue
        parent_key = ".".join(parts[:depth])
        parent = OmegaConf.select(reference, parent_key) if parent_key else reference
        added = OmegaConf.select(cfg, prefix, default=None)
        if isinstance(added, DictConfig) and "_target_" in added:
            return  # a new instantiated object (a callback, a logger): its class checks it
        if isinstance(parent, DictConfig) and ("_target_" in parent or len(parent) == 0):
            return  # keywords of an instantiated node, or a mapping meant for additions
        valid = sorted(str(k) for k in parent) if isinstance(parent, DictConfig) else []
        where = f"in {parent_key}" if parent_key else "at the top level"
        elsewhere = _paths_ending_in(reference, parts[depth])
        hint = (
            f"; it is a key of {' and '.join(p.rsplit('.', 1)[0] for p in elsewhere)}: "
            f"write {' or '.join(p + line[line.index('=') :] for p in elsewhere)}"
            if elsewhere and "=" in line
            else ""
        )
        raise ConfigError(
            f"{line}: unknown key {prefix!r}{suggest([parts[depth]], valid)}{hint}; no config "
            f"defines it {where}, so nothing would read it. Valid keys {where}: {valid}"
        )


def _paths_ending_in(reference: DictConfig, name: str, limit: int = 3) -> list[str]:
    """Dotted paths of ``reference`` (outside ``hydra``) whose last key is ``name``: where a
    key given at the wrong level belongs (``device`` -> ``predictor.device``).
    """
    # a path an override can write: mappings only (an override has no [i]), 2 to 5 keys deep
    paths = [p for p, _ in _nodes(reference) if "[" not in p and p.count(".") in range(1, 5)]
    return [p for p in paths if p.rsplit(".", 1)[1] == name][:limit]


def _nodes(node: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """Every ``(dotted path, node)`` of a config (``hydra`` left out), parents first."""
    yield path, node
    if isinstance(node, ListConfig):
        for i in range(len(node)):
            yield from _nodes(node._get_node(i), f"{path}[{i}]")
    elif isinstance(node, DictConfig):
        for key in map(str, node):
            child = f"{path}.{key}" if path else key
            if child != "hydra":
                yield from _nodes(node._get_node(key), child)


_MISSING = object()


def check_instantiated_nodes(cfg: DictConfig) -> None:
    """Check every ``_target_`` node of ``cfg`` (except ``hydra``) against its class."""
    for path, node in _nodes(cfg):
        if isinstance(node, DictConfig) and "_target_" in node:
            check_call_node(node, path)


def check_call_node(node: DictConfig, path: str) -> None:
    """Check one ``_target_`` node: the target imports, takes every key, and each value fits
    the annotation of its parameter.
    """
    values = {}
    for key in node:
        try:  # an interpolation only the app can resolve is left out
            values[str(key)] = to_container(node[key])
        except Exception:  # noqa: BLE001
            continue
    typed_arguments(_import_target(str(values.get("_target_")), path), values, path)


def check_values(target: Any, values: dict[str, Any], where: str, name: str | None = None) -> None:
    """Check keyword arguments ``values`` for ``target`` (a class, dataclass or function):
    each must be a parameter (unless it takes ``**kwargs``) and fit its annotation. Nested
    instantiated nodes (dicts with ``_target_``) are left to their own check.

    Raises:
        ConfigError: naming ``where.key``.
    """
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):
        return
    params = signature.parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    hints = type_hints(target)
    name = name or f"{getattr(target, '__module__', '')}.{getattr(target, '__qualname__', target)}"
    for key, value in values.items():
        full = f"{where}.{key}" if where else key
        param = params.get(key)
        if param is None or param.kind in _VARIADIC:
            if takes_any:
                continue
            valid = [k for k, p in params.items() if p.kind is not inspect.Parameter.VAR_POSITIONAL]
            raise ConfigError(
                f"{full}: unknown key{suggest([key], valid)}; {name} takes {sorted(valid)}"
            )
        if isinstance(value, dict) and "_target_" in value:
            continue
        hint = hints.get(key)
        if hint is not None and not value_matches(value, hint, param.default):
            raise ConfigError(f"{full}={value!r}: expected {describe_type(hint)} ({name})")


_VARIADIC = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)


def check_device(device: Any, where: str) -> None:
    """Refuse a torch device this machine does not have (``cuda`` on a CPU-only torch).

    Raises:
        ConfigError: naming ``where``, the device and what is available.
    """
    problem = device_problem(device)
    if problem is not None and problem.startswith("is not"):
        raise ConfigError(f"{where}={device!r} {problem}")
    if problem is not None:
        raise ConfigError(f"{where}={device}: {problem}; use {where}=cpu")


def check_accelerator(trainer: Any) -> None:
    """Refuse a Lightning accelerator this machine does not have (``trainer=gpu`` on a
    CPU-only torch), before Lightning says "No supported gpu backend found!".

    Raises:
        ConfigError: naming ``trainer.accelerator`` and the group to choose instead.
    """
    accelerator = str(trainer.get("accelerator", "auto")).lower() if trainer else "auto"
    device = {"gpu": "cuda", "cuda": "cuda", "mps": "mps"}.get(accelerator)
    problem = device_problem(device) if device else None
    if problem is not None:
        group = " (trainer=gpu)" if device == "cuda" else ""
        ddp = " (or trainer=ddp for several CPU processes)" if device == "cuda" else ""
        raise ConfigError(
            f"trainer.accelerator={accelerator}{group}: {problem}; use trainer=cpu{ddp}"
        )


#: Options added after datasets were already made, whose null is the behaviour from before
#: them: a record without the key matches the option at null (and only these: elsewhere null
#: may mean something of its own, e.g. "automatic").
ADDED_WITH_NULL_DEFAULT = frozenset(
    {
        "max_supplementary",
        "supplementary_min_depth_m",
        "max_supplementary_per_object",
        "max_majors",
        "max_candidates",
    }
)


def _without_nulls(value: Any) -> Any:
    """``value`` with the null-valued ``ADDED_WITH_NULL_DEFAULT`` keys dropped, recursively."""
    if isinstance(value, dict):
        return {
            k: _without_nulls(v)
            for k, v in value.items()
            if not (v is None and k in ADDED_WITH_NULL_DEFAULT)
        }
    if isinstance(value, list):
        return [_without_nulls(v) for v in value]
    return value


def check_resume_settings(path: Any, fingerprint: dict[str, Any], overwrite: bool) -> None:
    """Refuse to resume into outputs made with other settings; record the settings at ``path``.

    A folder of resumable outputs (grasp databases, shards) keeps the settings that made them
    in a JSON file. Resuming with other settings would mix outputs of both without a word, so
    it is a ConfigError naming the changed keys, unless ``overwrite`` (whose caller removes or
    replaces what the old settings made).
    """
    import json
    from pathlib import Path

    from graspnet2.atomic import atomic_write_json

    path = Path(path)
    current = json.loads(json.dumps(fingerprint, sort_keys=True, default=str))
    if path.is_file() and not overwrite:
        try:
            previous = json.loads(path.read_text())
        except (OSError, ValueError):
            previous = None  # a damaged record: the outputs' own checks still apply
        if isinstance(previous, dict):  # a record from before a rename
            from graspnet2.pipelines.renamed_keys import renamed_record

            previous = renamed_record(previous)
        # an option added later at null (its "off" value) made the same outputs as a record from
        # before the option existed
        was, now = _without_nulls(previous), _without_nulls(current)
        if isinstance(was, dict) and was != now:
            changed = sorted(k for k in set(was) | set(now) if was.get(k) != now.get(k))
            raise ConfigError(
                f"{path.parent} was made with other settings (changed: {changed}; "
                f"{describe_changes(was, now)}); resuming needs the same ones: choose another "
                "output folder / run_name, or overwrite=true"
            )
    atomic_write_json(path, current, indent=1, sort_keys=True)
