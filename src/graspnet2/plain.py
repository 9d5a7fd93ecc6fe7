"""The one converter to plain data: what JSON, YAML, loggers and weights_only checkpoints hold."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np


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
