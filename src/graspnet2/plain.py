"""The one converter to plain data (what JSON, YAML, loggers and weights_only checkpoints hold)
and the one back.

:func:`to_plain` writes a value as plain data; :func:`build` reads plain values (a YAML file's, a
checkpoint's, a Hydra node's) into a dataclass: keys by name, nested dataclasses by their path
(``model.backbone.sa[1]: unknown key(s) ['radius_m']``), the rest by the class itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import PurePath
from typing import Any, TypeVar

import numpy as np

from graspnet2.typecheck import (
    dataclass_in,
    dataclass_items,
    describe_type,
    type_hints,
    value_matches,
)

T = TypeVar("T")


def to_plain(value: Any, *, nan_as_none: bool = False, use_to_dict: bool = False) -> Any:
    """``value`` with dataclasses and mappings as dicts (``str`` keys), tuples and lists as
    lists, numpy arrays and scalars as lists and Python numbers, and paths as strings,
    recursively; anything else as it is.

    Args:
        value: the data.
        nan_as_none: NaN floats become None (JSON has no NaN).
        use_to_dict: a dataclass with a ``to_dict()`` method is converted by it (its saved
            form) instead of field by field.
    """

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            to_dict = getattr(v, "to_dict", None) if use_to_dict else None
            if callable(to_dict):
                return plain(to_dict())
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        if isinstance(v, np.ndarray):
            return plain(v.tolist())
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, PurePath):
            return str(v)
        if nan_as_none and isinstance(v, float) and math.isnan(v):
            return None
        return v

    return plain(value)


def build(cls: type[T], values: Any, where: str, error: type[Exception] = ValueError) -> T:
    """Dataclass ``cls`` from a plain mapping, its nested dataclasses from theirs.

    A key ``cls`` lacks is named with the valid keys and a close match, a missing required key
    by name, a value that does not fit its field's annotation with the kind it takes. A mapping
    given for a dataclass field (``X`` or ``X | None``), or each item of a ``tuple[X, ...]``
    field, is built in turn under its path (``model.backbone.sa[1]``); other lists become
    tuples; ``_target_`` (the builder a Hydra node names) is ignored. The class's own checks
    then run: their ``TypeError`` or ``ValueError`` comes back as ``error`` prefixed with
    ``where``.

    Raises:
        error: naming the path of the key or value.
    """
    if values is None:
        values = {}
    if not isinstance(values, Mapping):
        raise error(f"{where}: expected a mapping, got {values!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    given = {str(k): v for k, v in values.items() if k != "_target_"}
    unknown = sorted(set(given) - set(fields))
    if unknown:
        raise error(
            f"{where}: unknown key(s) {unknown}; valid keys: {sorted(fields)}"
            f"{suggest(unknown, fields)}"
        )
    missing = [n for n, f in fields.items() if n not in given and _required(f)]
    if missing:
        raise error(f"{where}: missing key(s) {missing}")
    hints = type_hints(cls)
    kwargs = {
        name: _field_value(hints.get(name), value, fields[name].default, f"{where}.{name}", error)
        for name, value in given.items()
    }
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        said, tail = str(exc), where.rsplit(".", 1)[-1]
        if said.startswith(f"{tail}."):  # the class names the field as its path does: once
            raise error(f"{where}{said[len(tail) :]}") from exc
        raise error(f"{where}: {said}") from exc


def _required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _field_value(hint: Any, value: Any, default: Any, key: str, error: type[Exception]) -> Any:
    """A field's value for :func:`build`: nested dataclasses built, lists as tuples."""
    nested = dataclass_in(hint)
    if nested is not None and isinstance(value, Mapping):
        return build(nested, value, key, error)
    items = dataclass_items(hint)
    if items is not None:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise error(f"{key}: expected a list of {items.__name__} mappings, got {value!r}")
        return tuple(
            build(items, v, f"{key}[{i}]", error) if isinstance(v, Mapping) else v
            for i, v in enumerate(value)
        )
    if hint is not None and not value_matches(value, hint, default):
        raise error(f"{key}={value!r}: expected {describe_type(hint)}")
    return tuple(value) if isinstance(value, list) else value


def suggest(keys: list[str], valid: Any) -> str:
    """`` (did you mean x?)`` for the keys with a close valid match, else ``""``."""
    import difflib

    close = [m for k in keys for m in difflib.get_close_matches(k, [str(v) for v in valid], n=1)]
    return f" (did you mean {', '.join(close)}?)" if close else ""
