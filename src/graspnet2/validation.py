"""Declared field checks of the frozen dataclasses: ranges, integers, choices, pairs, shapes.

A config class declares what each field admits beside its default, and checks only what
crosses fields in code (its ``__post_init__`` runs after the declared checks)::

    @frozen_config(SimConfigError)
    class RenderConfig:
        backend: str = checked("embree", choices=RENDER_BACKENDS)
        max_depth_m: float = checked(3.0, gt=0)
        near_m: float = checked(0.02, gt=0, lt="max_depth_m")  # a bound naming a field

        def __post_init__(self) -> None:
            ...  # what no declaration says stays code

The field's annotation says what kind of value it takes (``int`` an integer, ``float`` a
number, ``bool`` true or false, ``X | None`` also None, ``tuple[float, float]`` two numbers,
``tuple[int, ...]`` a list, a class an instance of it: a nested config given as a mapping is
refused, unless ``frozen_config(coerce=True)`` built it); the declaration adds bounds, choices
and a unit. Every failure raises the class's own error naming the field, what it must be and
the value given,
``<prefix><name> must be <what>, got <value>``::

    tote_size_m must be > 0, got -0.1
    ApproachConfig.cell_m must be > 0 m, got 0.0
    gripper 'panda': finger_length_m must be finite and > 0, got nan
    max_candidates must be >= 1 or None, got 0
    min_objects must be an integer >= 1, got 1.5
    drop_height_range_m must be a finite (min, max) pair with 0 <= min <= max, got (0.3, 0.1)
    near_m must be > 0 and < max_depth_m (3), got 5.0
    points must have shape (K, 3) with K = 5 (poses), got (4, 3)

Why not pydantic dataclasses (probed with pydantic 2.14): its lax mode takes ``"2"`` and
``True`` for an ``int``, its strict mode refuses a list for a tuple, a mapping for a nested
dataclass and numpy integers, so today's rules would need custom types per field plus a
translator of its errors into these messages: no shorter than this module.

A mapping becomes one of these dataclasses through :func:`graspnet2.plain.build`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
import os
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from graspnet2.plain import build
from graspnet2.typecheck import check_field_types, dataclass_in, type_hints

T = TypeVar("T")

_KEY = "graspnet2.check"


@dataclass(frozen=True)
class Check:
    """What a field admits beside its annotation; the keywords of :func:`checked`/:func:`spec`.

    Attributes:
        gt, ge, lt, le: bounds of a number (of each number of a tuple field); a bound may name
            another field (``lt="max_depth_m"``: a check across two fields, declared).
        choices: the values a field may take (``one of [...]``).
        finite: refuse NaN and infinities (numbers; default True).
        ordered: a ``tuple[float, float]`` field is a (min, max) pair: min <= max.
        nonempty: a ``tuple[X, ...]`` field needs at least one value, a ``str`` field a character.
        distinct: the values of a ``tuple[X, ...]`` field differ.
        multiple_of: an integer field is a multiple of this.
        unit: written after the bounds (``must be >= 0 m``).
        implausible_above: a length in metres above this is a units mistake: the message
            says so (``... m is implausibly large: lengths are metres ...``).
        note: why, or what None means, in brackets after the rule
            (``max_majors must be >= 1 or None (None: plan all N), got 0``).
        shape: an ``np.ndarray`` field's shape (stored as float64), or a tuple field's length:
            numbers, or names bound by the first field that uses them (``("K", 4, 4)`` then
            ``("K", 3)``: K grasps in both).
        message: replaces the message; formatted with ``prefix``, ``name``, ``value`` and
            ``options`` (the choices, comma-separated).
    """

    gt: float | str | None = None
    ge: float | str | None = None
    lt: float | str | None = None
    le: float | str | None = None
    choices: tuple[Any, ...] | None = None
    finite: bool = True
    ordered: bool = False
    nonempty: bool = False
    distinct: bool = False
    multiple_of: int | None = None
    unit: str = ""
    implausible_above: float | None = None
    note: str = ""
    message: str | None = None
    shape: tuple[int | str, ...] | None = None
    shown: tuple[tuple[str, str], ...] = ()  # named bounds as written: ("lt", "max_depth_m (3)")

    def on(self, obj: Any) -> Check:
        """This check with the bounds that name fields of ``obj`` set to their values (dropped
        while a value is not a number: its own check names it).
        """
        named = self.named_bounds()
        if not named:
            return self
        values: dict[str, Any] = {k: getattr(obj, b, None) for k, b in named.items()}
        values = {k: v if _is_number(v) else None for k, v in values.items()}
        shown = tuple((k, f"{named[k]} ({_number(v)})") for k, v in values.items() if v is not None)
        return dataclasses.replace(self, **values, shown=shown)

    def named_bounds(self) -> dict[str, str]:
        """The bounds that name another field: ``{"lt": "max_depth_m"}``."""
        return {k: b for k, _ in _OPS if isinstance(b := getattr(self, k), str)}

    def bounds(self) -> str:
        """``> 0``, ``>= 1``, ``in (0, 1]``, ``> 0 and < max_depth_m (3)``, or '' without bounds
        (the unit appended).
        """
        shown = dict(self.shown)
        terms = [
            (op, shown.get(k) or _number(b))
            for k, op in _OPS
            if (b := getattr(self, k)) is not None
        ]
        if len(terms) == 2 and not shown and terms[0][0][0] == ">":
            (low_op, low), (high_op, high) = terms
            left, right = "(" if low_op == ">" else "[", ")" if high_op == "<" else "]"
            text = f"in {left}{low}, {high}{right}"
        else:
            text = " and ".join(f"{op} {b}" for op, b in terms)
        return f"{text} {self.unit}" if text and self.unit else text

    def admits(self, x: float) -> bool:
        """Whether the number ``x`` lies within the bounds (:meth:`on` set the named ones)."""
        return all(_COMPARE[op](x, b) for k, op in _OPS if (b := getattr(self, k)) is not None)


_OPS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
_COMPARE = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}


def spec(**rules: Any) -> dict[str, Check]:
    """The ``metadata`` of a checked field without a plain default:
    ``field(default_factory=..., metadata=spec(ge=0))``, ``field(metadata=spec(gt=0))``.
    """
    return {_KEY: Check(**rules)}


def checked(default: T, **rules: Any) -> T:
    """A dataclass field with ``default`` whose value :func:`validate_fields` checks against
    ``rules`` (:class:`Check`): ``checked(0.2, gt=0, unit="m")``.
    """
    return typing.cast(T, dataclasses.field(default=default, metadata=spec(**rules)))


@dataclass(frozen=True)
class _Kind:
    """What a field's annotation takes: ``int``/``float``/``bool``/``str`` values or
    ``instance``s of ``cls``, a scalar or a tuple (``length`` None for ``tuple[X, ...]``),
    None or not.
    """

    value: str
    optional: bool
    sequence: bool = False
    length: int | None = None
    cls: type | None = None

    def words(self, check: Check) -> str:
        """What a value of this kind must be, in a user's words: ``an integer >= 1``."""
        bounds = check.bounds()
        if check.choices is not None:
            return f"one of {list(check.choices)}"
        if self.sequence and check.ordered:
            low, high = _pair_bounds(check)
            return f"a finite (min, max) pair with {low}min <= max{high}"
        if self.sequence:
            noun = f"{self.cls.__name__} object" if self.cls else _NOUNS.get(self.value, "number")
            empty = "non-empty " if check.nonempty else ""
            noun = f"distinct {noun}" if check.distinct else noun
            count = f"{self.length} {noun}s" if self.length else f"a {empty}list of {noun}s"
            return f"{count} {bounds}".rstrip()
        if self.value == "bool":
            return "true or false"
        if self.value == "str":
            return "a non-empty string" if check.nonempty else "a string"
        if self.cls is not None:
            name = self.cls.__name__
            return f"{'an' if name[0] in 'AEIOU' else 'a'} {name}"
        if self.value == "int":
            multiple = f" and a multiple of {check.multiple_of}" if check.multiple_of else ""
            return f"an integer {bounds}".rstrip() + multiple
        return bounds or "finite"


_NOUNS = {"int": "integer", "float": "number", "bool": "true/false value", "str": "string"}


class _Invalid(Exception):
    """A declared check failed: ``what`` the value must be (``None``: the message is set)."""

    def __init__(self, what: str | None = None, message: str | None = None) -> None:
        super().__init__(what)
        self.what = what
        self.message = message


@typing.dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field,))
def frozen_config(
    error: type[Exception],
    *,
    prefix: str = "",
    types: bool = False,
    coerce: bool = False,
    eq: bool = True,
) -> Callable[[type[T]], type[T]]:
    """A frozen dataclass that checks its declared fields on construction.

    Replaces ``@dataclass(frozen=True)`` plus a ``__post_init__`` calling
    :func:`validate_fields`: the class's own ``__post_init__``, if any, then holds only what
    crosses fields, and runs after the declared checks. A string for a ``Path`` field (or
    each of a ``tuple[Path, ...]``) becomes a ``Path`` first and, with ``coerce``, a mapping
    given for a nested dataclass field that dataclass (:func:`graspnet2.plain.build`).
    ``prefix`` may name fields: ``"gripper '{self.name}': "``; ``eq=False`` for value objects
    holding arrays. The other arguments are :func:`validate_fields`'.
    """

    def wrap(cls: type[T]) -> type[T]:
        # the class's own cross-field checks, else those it inherits (not the parent's wrapper)
        own = cls.__dict__.get("__post_init__", getattr(cls, "_cross_field_checks", None))

        def __post_init__(self: Any) -> None:
            where = prefix.format(self=self)
            _coerce(self, error, where, nested=coerce)
            validate_fields(self, error, prefix=where, types=types, coerce=coerce)
            if own is not None:
                own(self)

        cls.__post_init__ = __post_init__  # type: ignore[attr-defined]
        cls._cross_field_checks = own  # type: ignore[attr-defined]
        return dataclass(frozen=True, eq=eq)(cls)

    return wrap


def _coerce(obj: Any, error: type[Exception], where: str, nested: bool) -> None:
    """Paths given as strings become ``Path``s; with ``nested``, mappings become dataclasses."""
    for name, hint in type_hints(type(obj)).items():
        value = getattr(obj, name, None)
        if hint in (Path, Path | None) and isinstance(value, str | os.PathLike):
            object.__setattr__(obj, name, Path(value))
        elif hint == tuple[Path, ...] and isinstance(value, Sequence | os.PathLike):
            if isinstance(value, str | os.PathLike):
                raise error(
                    f"{where}{name} must be a list of directories, got the single path {value!r}"
                )
            object.__setattr__(obj, name, tuple(Path(v) for v in value))
        elif nested and (cls := dataclass_in(hint)) is not None and isinstance(value, Mapping):
            object.__setattr__(obj, name, build(cls, value, f"{where}{name}", error))


def validate_fields(
    obj: Any, error: type[Exception], *, prefix: str = "", types: bool = False, coerce: bool = False
) -> None:
    """Check every declared field of the dataclass ``obj``; call it from ``__post_init__``.

    Args:
        obj: the dataclass instance.
        error: the exception class to raise (the package's config error).
        prefix: put before the field name in messages (``ApproachConfig.``, ``gripper 'x': ``).
        types: first check every field against its annotation (:func:`check_field_types`:
            ``PredictorConfig.nms='yes': expected true or false, got str``).
        coerce: store numbers as the annotation's type (an int as float, an integral float
            as int, a list as a tuple), as read from YAML.

    Raises:
        error: naming the first field, in declaration order, whose value is refused.
    """
    if types:
        check_field_types(obj, error)
    dims: dict[str, tuple[int, str]] = {}  # named dimensions: their size, the field that set it
    for name, check, kind in _declared(type(obj)):
        value = getattr(obj, name)
        if value is None and kind.optional:
            continue
        check = check.on(obj)
        try:
            stored = (
                _checked_shape(value, check, kind, dims, name)
                if check.shape
                else _checked(value, check, kind)
            )
        except _Invalid as bad:
            raise error(_message(bad, prefix, name, value, check, kind)) from None
        if coerce and stored is not value:
            object.__setattr__(obj, name, stored)


def _message(bad: _Invalid, prefix: str, name: str, value: Any, check: Check, kind: _Kind) -> str:
    shown = type(value).__name__ if kind.cls and not kind.sequence else _show(value)
    if check.message is not None:
        options = ", ".join(str(c) for c in check.choices or ())
        return check.message.format(prefix=prefix, name=name, value=shown, options=options)
    if bad.message is not None:
        return f"{prefix}{name}{bad.message}"
    none = " or None" if kind.optional else ""
    note = f" ({check.note})" if check.note else ""
    return f"{prefix}{name} must be {bad.what}{none}{note}, got {shown}"


_TYPES: dict[str, type | tuple[type, ...]] = {"bool": (bool, np.bool_), "str": str}


def _checked(value: Any, check: Check, kind: _Kind) -> Any:
    """``value`` as stored (coerced to the annotation's type); :class:`_Invalid` if refused."""
    if kind.sequence:
        return _checked_sequence(value, check, kind)
    if check.choices is not None or kind.cls is not None or kind.value in _TYPES:
        admitted = (
            value in check.choices
            if check.choices is not None
            else isinstance(value, kind.cls or _TYPES[kind.value])
        )
        admitted = admitted and not (check.nonempty and isinstance(value, str) and not value)
        if not admitted:
            raise _Invalid(kind.words(check))
        return bool(value) if kind.value == "bool" else value
    return _checked_number(value, check, kind)


def _checked_number(value: Any, check: Check, kind: _Kind) -> Any:
    words = kind.words(check)
    if not isinstance(value, numbers.Real) or isinstance(value, bool | np.bool_):
        raise _Invalid(words if kind.value == "int" else f"a number {check.bounds()}".rstrip())
    if kind.value == "int":
        if not float(value).is_integer() or (check.multiple_of and value % check.multiple_of):
            raise _Invalid(words)
        number: float = int(value) if isinstance(value, numbers.Integral) else int(float(value))
    else:
        number = float(value)
        if check.finite and not math.isfinite(number):
            raise _Invalid(f"finite and {words}" if check.bounds() else "finite")
    if not check.admits(number):  # an integer out of range: the range alone
        raise _Invalid(check.bounds())
    if check.implausible_above is not None and number > check.implausible_above:
        raise _Invalid(
            message=f"={_show(value)} m is implausibly large: lengths are metres (did you give "
            "millimetres?)"
        )
    return number


def _checked_sequence(value: Any, check: Check, kind: _Kind) -> tuple[Any, ...]:
    words = kind.words(check)
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence):
        raise _Invalid(words)
    if (kind.length is not None and len(value) != kind.length) or (check.nonempty and not value):
        raise _Invalid(words)
    element = _Kind(kind.value, optional=False, cls=kind.cls)
    try:
        out = tuple(_checked(v, check, element) for v in value)
    except _Invalid:
        raise _Invalid(words) from None
    if (check.ordered and not out[0] <= out[1]) or (check.distinct and len(set(out)) < len(out)):
        raise _Invalid(words)
    return out


def _checked_shape(
    value: Any, check: Check, kind: _Kind, dims: dict[str, tuple[int, str]], name: str
) -> Any:
    """``value`` of the declared shape (an array as float64, a tuple field: its length);
    binds its named dimensions in ``dims`` (to their size and the field ``name``).
    """
    assert check.shape is not None
    if kind.sequence:
        out: Any = _checked_sequence(value, check, kind)
        got: tuple[int, ...] = (len(out),)
    else:
        try:
            out = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise _Invalid(message=f" must be an array of numbers of shape {check.shape}") from None
        got = out.shape
    want = [dims[d][0] if d in dims else d for d in check.shape]
    if len(got) != len(want) or any(
        w != g for w, g in zip(want, got, strict=False) if isinstance(w, int)
    ):
        bound = ", ".join(f"{d} = {dims[d][0]} ({dims[d][1]})" for d in check.shape if d in dims)
        shape = f"({', '.join(map(str, check.shape))}{',' * (len(want) == 1)})"
        raise _Invalid(message=f" must have shape {shape}{bound and ' with '}{bound}, got {got}")
    if not kind.sequence and check.finite and not np.all(np.isfinite(out)):
        raise _Invalid(message=" contains NaN or infinite values")
    for d, n in zip(check.shape, got, strict=True):
        if isinstance(d, str):
            dims.setdefault(d, (n, name))  # the first field to use a name sets it
    return out


def _pair_bounds(check: Check) -> tuple[str, str]:
    """The bounds of a (min, max) pair either side of ``min <= max``: ``0 <= ``, `` <= 90``."""
    lows, highs = (("<", check.gt), ("<=", check.ge)), (("<", check.lt), ("<=", check.le))
    low = next((f"{_number(b)} {op} " for op, b in lows if b is not None), "")
    high = next((f" {op} {_number(b)}" for op, b in highs if b is not None), "")
    return low, high


_DECLARED: dict[type, list[tuple[str, Check, _Kind]]] = {}


def _declared(cls: type) -> list[tuple[str, Check, _Kind]]:
    """(name, check, kind) of the checked fields of ``cls``, in declaration order (cached)."""
    if cls not in _DECLARED:
        hints = type_hints(cls)
        declared = [
            (f.name, f.metadata[_KEY], _kind(hints.get(f.name, Any)))
            for f in dataclasses.fields(cls)
            if _KEY in f.metadata
        ]
        # a bound naming a field is checked after that field's own checks: a bad max_objects
        # is named as such, not as the bound of min_objects
        _DECLARED[cls] = sorted(declared, key=lambda d: bool(d[1].named_bounds()))
    return _DECLARED[cls]


def _kind(hint: Any) -> _Kind:
    """The kind of value the annotation ``hint`` takes."""
    optional = False
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        hint = args[0] if len(args) == 1 else Any
    if typing.get_origin(hint) is tuple:
        items = typing.get_args(hint)
        length = None if len(items) == 2 and items[1] is Ellipsis else len(items)
        element = _kind(items[0]) if items else _Kind("float", False)
        return _Kind(element.value, optional, sequence=True, length=length, cls=element.cls)
    names = {int: "int", float: "float", bool: "bool", str: "str"}
    if isinstance(hint, type) and hint not in names:
        return _Kind("instance", optional, cls=hint)
    return _Kind(names.get(hint, "float"), optional)


def _number(x: float | str) -> str:
    """A bound as written: ``0``, ``0.5``, ``1e-05``, ``1.5708`` (pi / 2); a field name as is."""
    if isinstance(x, str):
        return x
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{float(x):.6g}"


def _is_number(value: Any) -> bool:
    """A finite real number, not a bool."""
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool | np.bool_)
        and math.isfinite(value)
    )


def _show(value: Any) -> str:
    """A refused value as the message shows it: numbers plainly, the rest as repr."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_):
        return str(value)
    return repr(value)
