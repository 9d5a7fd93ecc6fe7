"""Turning Hydra config nodes into the library's typed dataclasses, with clear errors."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

from graspnet2.exceptions import Graspnet2Error

T = TypeVar("T")


class ConfigError(Graspnet2Error, ValueError):
    """A configuration value or key is wrong."""


def to_container(node: Any) -> Any:
    """A resolved plain-Python copy of a config node (dicts, lists, scalars); plain values as
    they are (omegaconf is imported only for config nodes, so plain dicts need no Hydra)."""
    if not type(node).__module__.startswith("omegaconf"):
        return node
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True)


def to_dataclass(cls: type[T], node: Any, where: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, recursing into nested dataclass fields.

    Raises:
        ConfigError: on a key the dataclass does not have (listing the valid ones) or a value
            the dataclass rejects.
    """
    values = to_container(node) or {}
    if not isinstance(values, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {values!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {unknown}; valid keys: {sorted(fields)}"
        )
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        hint = hints.get(name)
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[name] = to_dataclass(hint, value, f"{where}.{name}" if where else name)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc
