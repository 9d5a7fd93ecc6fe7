"""graspnet2.validation: declared field checks and their messages."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from graspnet2.validation import checked, frozen_config, spec, validate_fields


class Bad(ValueError):
    pass


@dataclass(frozen=True)
class _Probe:
    size_m: float = checked(0.2, gt=0, unit="m")
    count: int = checked(3, ge=1)
    fraction: float | None = checked(None, gt=0, le=1)
    span: tuple[float, float] = checked((0.05, 0.25), ge=0, ordered=True)
    betas: tuple[float, float] = checked((0.9, 0.99), ge=0, lt=1)
    widths: tuple[int, ...] = checked((8, 16), ge=1, nonempty=True)
    mode: str = checked("fast", choices=("fast", "slow"))
    offset: float = checked(-0.01)
    opening_m: float = checked(0.06, gt=0, implausible_above=0.5)
    flag: bool = checked(False)
    unchecked: float = 1.0

    def __post_init__(self) -> None:
        validate_fields(self, Bad, prefix="probe ", coerce=True)


@dataclass(frozen=True)
class _Nested:
    inner: _Probe = field(default_factory=_Probe, metadata=spec())
    limit: int | None = checked(None, ge=1, le=64, note="None: no limit")

    def __post_init__(self) -> None:
        validate_fields(self, Bad)


@dataclass(frozen=True)
class _Required:
    shape: str = field(metadata=spec(choices=("box",), message="unknown shape {value}"))
    width_m: float = field(metadata=spec(gt=0))

    def __post_init__(self) -> None:
        validate_fields(self, Bad)


@pytest.mark.parametrize(
    "values, words",
    [
        ({"size_m": 0.0}, "probe size_m must be > 0 m, got 0.0"),
        ({"size_m": math.nan}, "probe size_m must be finite and > 0 m, got nan"),
        ({"size_m": "0.2"}, "probe size_m must be a number > 0 m, got '0.2'"),
        ({"size_m": True}, "probe size_m must be a number > 0 m, got True"),
        ({"count": 0}, "probe count must be >= 1, got 0"),
        ({"count": 1.5}, "probe count must be an integer >= 1, got 1.5"),
        ({"fraction": 1.5}, r"probe fraction must be in \(0, 1\] or None, got 1.5"),
        ({"span": (0.3, 0.1)}, r"span must be a finite \(min, max\) pair with 0 <= min <= max"),
        ({"span": 0.1}, r"span must be a finite \(min, max\) pair"),
        ({"betas": (0.9,)}, r"betas must be 2 numbers in \[0, 1\), got \(0.9,\)"),
        ({"widths": ()}, r"widths must be a non-empty list of integers >= 1, got \(\)"),
        ({"widths": (8, 0)}, "widths must be a non-empty list of integers >= 1"),
        ({"mode": "medium"}, r"probe mode must be one of \['fast', 'slow'\], got 'medium'"),
        ({"offset": math.inf}, "probe offset must be finite, got inf"),
        ({"opening_m": 60.0}, "probe opening_m=60.0 m is implausibly large: lengths are metres"),
        ({"flag": "yes"}, "probe flag must be true or false, got 'yes'"),
    ],
)
def test_a_refused_value_names_the_field_and_what_it_must_be(values, words) -> None:
    with pytest.raises(Bad, match=words):
        _Probe(**values)


def test_values_are_stored_as_their_annotation_with_coerce() -> None:
    probe = _Probe(size_m=1, count=4.0, span=[0, 1], widths=[8], flag=np.bool_(True))
    assert probe.size_m == 1.0 and type(probe.size_m) is float
    assert probe.count == 4 and type(probe.count) is int
    assert probe.span == (0.0, 1.0) and probe.widths == (8,) and probe.flag is True
    assert _Probe(count=np.int64(2)).count == 2
    assert _Probe().unchecked == 1.0 and _Probe(unchecked=-5).unchecked == -5  # not declared


def test_fields_without_a_default_and_message_overrides() -> None:
    assert _Required("box", 0.1).width_m == 0.1
    with pytest.raises(Bad, match="unknown shape 'ball'"):
        _Required("ball", 0.1)
    with pytest.raises(Bad, match="width_m must be > 0, got -1"):
        _Required("box", -1)


def test_a_nested_config_must_be_an_instance_and_integers_name_their_range() -> None:
    with pytest.raises(Bad, match="inner must be a _Probe, got dict"):
        _Nested(inner={"size_m": 1.0})  # type: ignore[arg-type]
    with pytest.raises(Bad, match=r"limit must be in \[1, 64\] or None \(None: no limit\), got 0"):
        _Nested(limit=0)
    with pytest.raises(
        Bad, match=r"limit must be an integer in \[1, 64\] or None \(None: no limit\), got 2.5"
    ):
        _Nested(limit=2.5)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- frozen_config
@frozen_config(Bad, prefix="pair {self.name}: ", coerce=True)
class _Pair:
    name: str = "p"
    low: float = checked(0.0, ge=0)
    high: float = checked(1.0, ge=0)
    root: Path = Path(".")
    roots: tuple[Path, ...] = ()
    inner: _Probe = field(default_factory=_Probe, metadata=spec())

    def __post_init__(self) -> None:
        if self.low > self.high:  # the cross-field check runs after the declared ones
            raise Bad(f"pair {self.name}: low must not exceed high")


@frozen_config(Bad, prefix="child: ")
class _Child(_Pair):
    extra: int = checked(1, ge=0)


def test_frozen_config_checks_fields_then_the_class_own_checks() -> None:
    with pytest.raises(Bad, match=r"^pair q: low must be >= 0, got -1$"):
        _Pair(name="q", low=-1)
    with pytest.raises(Bad, match="low must not exceed high"):
        _Pair(low=2.0, high=1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        _Pair().low = 3.0  # type: ignore[misc]


def test_frozen_config_coerces_paths_and_builds_nested_mappings() -> None:
    pair = _Pair(root="data", roots=["a", "b"], inner={"count": 5})  # type: ignore[arg-type]
    assert pair.root == Path("data") and pair.roots == (Path("a"), Path("b"))
    assert isinstance(pair.inner, _Probe) and pair.inner.count == 5
    with pytest.raises(Bad, match="roots must be a list of directories, got the single path"):
        _Pair(roots="a")  # type: ignore[arg-type]
    with pytest.raises(Bad, match=r"^pair p: inner: probe count must be >= 1, got 0$"):
        _Pair(inner={"count": 0})  # type: ignore[arg-type]
    with pytest.raises(Bad, match=r"unknown key\(s\) \['cuont'\].*did you mean count"):
        _Pair(inner={"cuont": 1})  # type: ignore[arg-type]


def test_a_decorated_subclass_keeps_its_parent_checks() -> None:
    with pytest.raises(Bad, match="low must not exceed high"):
        _Child(low=2.0, high=1.0)
    with pytest.raises(Bad, match=r"^child: extra must be >= 0, got -1$"):
        _Child(extra=-1)
    assert _Child(root="x").root == Path("x")
