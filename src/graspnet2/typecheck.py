"""Does a value fit its annotation? The one type check of configs, CLI and Python API.

:func:`value_matches` reads an annotation the way a config file is written (a number, a
string, true/false, null, a list, a mapping); :func:`check_field_types` applies it to every
field of a dataclass, so a config built in Python (``PredictorConfig(nms="yes")``) is refused
with the field named, exactly as ``predictor.nms=yes`` is on the command line.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import enum
import inspect
import numbers
import os
import types
import typing
from typing import Any

import numpy as np


def value_matches(value: Any, hint: Any, default: Any = inspect.Parameter.empty) -> bool:
    """Whether a config value (plain Python: str, int, float, bool, None, list, dict) fits the
    annotation ``hint``. Types a config cannot express (callables, tensors, other classes)
    always fit; None fits a parameter whose default is None.
    """
    if value is None and default is None:
        return True
    if hint is Any or hint is inspect.Parameter.empty or isinstance(hint, (str, typing.TypeVar)):
        return True
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union or origin is types.UnionType:
        return any(value_matches(value, a) for a in args)
    if origin is typing.Literal:
        return value in args
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:  # numpy integers too; a bool is not a number here
        return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if hint is float:
        return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    base = origin or hint
    if not isinstance(base, type):
        return True
    if issubclass(base, (str, bytes)):
        return isinstance(value, str)
    if issubclass(base, collections.abc.Mapping):
        return isinstance(value, dict)
    if issubclass(base, (list, tuple, set, frozenset, collections.abc.Sequence)):
        return isinstance(value, (list, tuple))
    if issubclass(base, os.PathLike):
        return isinstance(value, (str, os.PathLike))
    if issubclass(base, enum.Enum):
        return isinstance(value, base) or value in {m.value for m in base} | set(base.__members__)
    if dataclasses.is_dataclass(base):
        return isinstance(value, (dict, base))
    if isinstance(value, (bool, int, float, str)):
        # a config scalar is never an instance of another class (Accelerator, Profiler, ...);
        # numbers.Number and the like still take numbers
        return isinstance(value, base)
    return True  # a list or mapping the target may convert itself


_TYPE_WORDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "list": "a list",
    "dict": "a mapping",
}


def describe_type(hint: Any) -> str:
    """``an integer``, ``an integer or null``, ``one of ['a', 'b']``: an annotation in a user's
    words.
    """
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        return f"one of {list(typing.get_args(hint))}"
    if origin is typing.Union or origin is types.UnionType:
        return " or ".join(describe_type(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "null"
    if isinstance(hint, type) and not typing.get_args(hint):
        return _TYPE_WORDS.get(hint.__name__, hint.__name__)
    return str(hint).replace("typing.", "")


def check_field_types(obj: Any, error: type[Exception]) -> None:
    """Raise ``error`` naming the first field of the dataclass ``obj`` whose value does not
    fit its annotation (the field's default None admits None; nested dataclasses are checked
    by their own ``__post_init__``).

    Args:
        obj: a dataclass instance (call it from ``__post_init__``).
        error: the exception class to raise (the module's config error).
    """
    hints = type_hints(type(obj))
    for f in dataclasses.fields(obj):
        hint, value = hints.get(f.name), getattr(obj, f.name)
        nested = dataclasses.is_dataclass(value) and not isinstance(value, type)
        if hint is not None and not nested and not value_matches(value, hint, f.default):
            raise error(
                f"{type(obj).__name__}.{f.name}={value!r}: expected {describe_type(hint)}, "
                f"got {type(value).__name__}"
            )


_HINTS: dict[Any, dict[str, Any]] = {}


def type_hints(target: Any) -> dict[str, Any]:
    """The resolved annotations of a dataclass's fields, a class's ``__init__`` parameters or
    a function's, cached ({} when they cannot be resolved).
    """
    if not isinstance(target, collections.abc.Hashable):
        return {}
    if target not in _HINTS:
        init = typing.cast(Any, target).__init__ if isinstance(target, type) else target
        found: dict[str, Any] = {}
        for candidate in ((target,) if dataclasses.is_dataclass(target) else ()) + (init,):
            try:
                found = typing.get_type_hints(candidate)
                break
            except Exception:  # noqa: BLE001 (unresolvable forward references: nothing to check)
                continue
        _HINTS[target] = found
    return _HINTS[target]


def dataclass_in(hint: Any) -> type | None:
    """The dataclass of annotation ``hint`` (``X`` or ``X | None``), else None."""
    args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    if typing.get_origin(hint) not in (None, typing.Union, types.UnionType) or len(args) != 1:
        return None
    return args[0] if isinstance(args[0], type) and dataclasses.is_dataclass(args[0]) else None


def dataclass_items(hint: Any) -> type | None:
    """X of ``tuple[X, ...]`` when X is a dataclass, else None."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        return dataclass_in(args[0])
    return None
