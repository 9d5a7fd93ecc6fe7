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


@frozen_config(Bad, coerce=True)
class _Range:
    low_m: float = checked(0.1, ge=0, lt="high_m", unit="m")  # a bound naming a field
    high_m: float = checked(0.5, gt=0, unit="m")


def test_a_bound_may_name_another_field() -> None:
    assert _Range(low_m=0.2, high_m=0.3).low_m == 0.2
    with pytest.raises(Bad, match=r"^low_m must be >= 0 and < high_m \(0.3\) m, got 0.4$"):
        _Range(low_m=0.4, high_m=0.3)
    # a bad high_m is named as such, not as the bound of low_m (declared first)
    with pytest.raises(Bad, match=r"^high_m must be > 0 m, got -1.0$"):
        _Range(low_m=0.4, high_m=-1.0)
    with pytest.raises(Bad, match=r"^high_m must be a number > 0 m, got 'x'$"):
        _Range(high_m="x")  # type: ignore[arg-type]


@frozen_config(Bad, prefix="set: ", coerce=True, eq=False)
class _Arrays:
    poses: np.ndarray = field(metadata=spec(shape=("K", 4, 4)))
    points: np.ndarray = field(metadata=spec(shape=("K", 3)))
    names: tuple[str, ...] = field(default=(), metadata=spec(distinct=True))
    pose: np.ndarray | None = field(default=None, metadata=spec(shape=(4, 4), finite=False))


def test_array_shapes_bind_named_dimensions_across_fields() -> None:
    made = _Arrays(poses=[np.eye(4)] * 2, points=np.zeros((2, 3), np.float32))  # type: ignore[arg-type]
    assert made.poses.shape == (2, 4, 4) and made.points.dtype == np.float64
    assert made.pose is None and _Arrays(np.zeros((0, 4, 4)), np.zeros((0, 3))).points.shape == (
        0,
        3,
    )
    with pytest.raises(
        Bad, match=r"^set: points must have shape \(K, 3\) with K = 2 \(poses\), got \(3, 3\)$"
    ):
        _Arrays(poses=np.zeros((2, 4, 4)), points=np.zeros((3, 3)))
    with pytest.raises(Bad, match=r"^set: poses must have shape \(K, 4, 4\), got \(4, 4\)$"):
        _Arrays(poses=np.eye(4), points=np.zeros((1, 3)))
    with pytest.raises(Bad, match=r"^set: points contains NaN or infinite values$"):
        _Arrays(poses=np.zeros((1, 4, 4)), points=np.full((1, 3), np.nan))
    with pytest.raises(Bad, match=r"points must be an array of numbers"):
        _Arrays(poses=np.zeros((1, 4, 4)), points=[["a", "b", "c"]])  # type: ignore[arg-type]
    nan_pose = np.full((4, 4), np.nan)  # finite=False admits it
    assert np.isnan(_Arrays(np.zeros((0, 4, 4)), np.zeros((0, 3)), pose=nan_pose).pose).all()  # type: ignore[union-attr]
    with pytest.raises(Bad, match=r"names must be a list of distinct strings, got \('a', 'a'\)"):
        _Arrays(np.zeros((0, 4, 4)), np.zeros((0, 3)), names=("a", "a"))


@frozen_config(Bad, coerce=True)
class _Stages:
    stages: tuple[_Range, ...] = field(metadata=spec(nonempty=True, shape=("L",)))
    widths: tuple[int, ...] = field(metadata=spec(shape=("L",)))
    name: str = checked("net", nonempty=True)
    crop_px: int = checked(32, ge=8, multiple_of=4)


def test_sequences_of_instances_lengths_names_and_multiples() -> None:
    made = _Stages(stages=[_Range()], widths=[8])  # type: ignore[arg-type]
    assert made.stages == (_Range(),) and made.widths == (8,)
    with pytest.raises(Bad, match=r"^stages must be a non-empty list of _Range objects, got \[\]$"):
        _Stages(stages=[], widths=())  # type: ignore[arg-type]
    with pytest.raises(Bad, match=r"stages must be a non-empty list of _Range objects, got \(\{"):
        _Stages(stages=({"low_m": 0.1},), widths=(8,))  # type: ignore[arg-type]  # build() makes mappings
    with pytest.raises(
        Bad, match=r"^widths must have shape \(L,\) with L = 1 \(stages\), got \(2,\)$"
    ):
        _Stages(stages=(_Range(),), widths=(8, 16))
    with pytest.raises(Bad, match=r"^name must be a non-empty string, got ''$"):
        _Stages(stages=(_Range(),), widths=(8,), name="")
    with pytest.raises(Bad, match=r"^crop_px must be an integer >= 8 and a multiple of 4, got 30$"):
        _Stages(stages=(_Range(),), widths=(8,), crop_px=30)


@frozen_config(Bad, prefix="inner.", coerce=True)
class _Inner:
    weight: float = checked(1.0, ge=0)


@frozen_config(Bad, coerce=True)
class _Outer:
    inner: _Inner = field(default_factory=_Inner, metadata=spec())


def test_a_nested_value_is_named_by_its_path_once() -> None:
    from graspnet2.plain import build

    # the class's own prefix is the path's last key: the message names the path, not both
    with pytest.raises(Bad, match=r"^lit.loss.inner.weight must be >= 0, got -1.0$"):
        build(_Outer, {"inner": {"weight": -1.0}}, "lit.loss", Bad)
