"""The one converter to plain data (graspnet2.plain.to_plain)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspnet2.plain import to_plain


@dataclass(frozen=True)
class _Inner:
    widths: tuple[int, ...] = (1, 2)
    root: Path = Path("/tmp/x")


@dataclass(frozen=True)
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    extra: dict = field(default_factory=lambda: {1: (np.float32(0.5), np.arange(2))})
    score: float = float("nan")


@dataclass(frozen=True)
class _Saved:
    a: int = 1

    def to_dict(self) -> dict:
        return {"saved_a": (self.a,)}


def test_nested_values_become_json_data() -> None:
    out = to_plain(_Outer())
    assert out["inner"] == {"widths": [1, 2], "root": "/tmp/x"}
    assert out["extra"] == {"1": [0.5, [0, 1]]}
    assert type(out["extra"]["1"][0]) is float and math.isnan(out["score"])
    assert json.loads(json.dumps(to_plain(_Outer(), nan_as_none=True)))["score"] is None


def test_to_dict_is_used_only_when_asked() -> None:
    assert to_plain(_Saved()) == {"a": 1}
    assert to_plain([_Saved()], use_to_dict=True) == [{"saved_a": [1]}]
