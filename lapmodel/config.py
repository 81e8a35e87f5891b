"""Settings files: TOML into typed, frozen records, with one reader and one validator.

Every settings file of racesim (scenarios, training files, the lap game's constants, cars,
circuits) is read here. A record is a frozen dataclass that derives from :class:`Checked`;
each field carries its checks in its annotation, so the bound of a number is written once,
next to the number::

    @dataclass(frozen=True)
    class RaceSpec(Checked):
        laps: Annotated[int, positive, at_most(1000)]

The checks run whenever a record is made, from a file or in code; :func:`build` adds the
file's types and names. An unknown key, a missing one, a wrong type or a value out of range
is one :class:`~lapmodel.errors.InputError` naming the file, the field and the value::

    scenarios/x.toml: race.laps: must be > 0, got -3

A check that relates two fields lives in the record's ``__post_init__`` and raises
:class:`FieldError`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
from collections.abc import Callable, Mapping
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin, get_type_hints

from lapmodel.errors import InputError

T = TypeVar("T")

Check = Callable[[Any], "str | None"]
"""A value check: None when the value is fine, else the problem (``"must be > 0"``)."""


class FieldError(InputError):
    """A record's field has a value out of range.

    Attributes:
        field: the field's name, or a dotted path below the record (``"cars[1].name"``).
        problem: what is wrong (``"must be > 0"``).
        value: the value it got.
    """

    def __init__(self, field: str, problem: str, value: Any) -> None:
        super().__init__(f"{field}: {problem}, got {value!r}")
        self.field, self.problem, self.value = field, problem, value


# ---------------------------------------------------------------------- checks
def positive(v: Any) -> str | None:
    """``> 0``."""
    return None if v > 0 else "must be > 0"


def non_negative(v: Any) -> str | None:
    """``>= 0``."""
    return None if v >= 0 else "must be >= 0"


def fraction(v: Any) -> str | None:
    """In ``[0, 1]``."""
    return None if 0.0 <= v <= 1.0 else "must lie in [0, 1]"


def open_fraction(v: Any) -> str | None:
    """In ``(0, 1]``."""
    return None if 0.0 < v <= 1.0 else "must lie in (0, 1]"


def not_empty(v: Any) -> str | None:
    """A string with more than blanks, or a list with an entry."""
    empty = not v.strip() if isinstance(v, str) else len(v) == 0
    return "must not be empty" if empty else None


def increasing(v: Any) -> str | None:
    """A list in strictly increasing order."""
    return None if all(b > a for a, b in zip(v, v[1:], strict=False)) else "must be strictly increasing"


def distinct(v: Any) -> str | None:
    """A list that names nothing twice."""
    for i, item in enumerate(v):
        if item in v[:i]:
            return f"must not name {item!r} twice"
    return None


def at_most(limit: float) -> Check:
    """``<= limit``."""
    def check(v: Any) -> str | None:
        return None if v <= limit else f"must be <= {limit:g}"
    return check


def interval(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Check:
    """In the interval from ``lo`` to ``hi``, each end closed unless said open."""
    text = f"must lie in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def check(v: Any) -> str | None:
        above = v > lo if lo_open else v >= lo
        below = v < hi if hi_open else v <= hi
        return None if above and below else text
    return check


def one_of(*choices: str) -> Check:
    """One of the given strings."""
    def check(v: Any) -> str | None:
        return None if v in choices else f"must be one of {', '.join(choices)}"
    return check


def min_length(n: int) -> Check:
    """A list of at least ``n`` entries."""
    def check(v: Any) -> str | None:
        return None if len(v) >= n else f"must hold at least {n} entries"
    return check


# ---------------------------------------------------------------------- records
class Checked:
    """Base of a settings record: the checks in its annotations run when it is made."""

    def __post_init__(self) -> None:
        for name, checks in _checks(type(self)).items():
            value = getattr(self, name)
            if value is None:
                continue
            for check in checks:
                problem = check(value)
                if problem:
                    raise FieldError(name, problem, value)


_HINTS: dict[Any, dict[str, Any]] = {}
_CHECKS: dict[Any, dict[str, tuple[Check, ...]]] = {}


def _hints(cls: Any) -> dict[str, Any]:
    if cls not in _HINTS:  # resolving the annotations is slow: once per record type
        _HINTS[cls] = get_type_hints(cls, include_extras=True)
    return _HINTS[cls]


def _checks(cls: Any) -> dict[str, tuple[Check, ...]]:
    if cls not in _CHECKS:
        hints = _hints(cls)
        _CHECKS[cls] = {f.name: tuple(c for c in hints[f.name].__metadata__ if callable(c))
                        for f in dataclasses.fields(cls) if get_origin(hints[f.name]) is Annotated}
    return _CHECKS[cls]


# ---------------------------------------------------------------------- reading
def read_toml(path: Path | Traversable, source: str, what: str = "file") -> dict[str, Any]:
    """Read a TOML file into nested dicts.

    Args:
        path: the file, on disk or in the package's data.
        source: how messages name the file.
        what: what the file is, for the message when it cannot be read (``"scenario"``).

    Raises:
        InputError: the file cannot be read, is not UTF-8 text, or is not TOML.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{source}: cannot read {what}: {exc.strerror or exc}") from None
    return parse_toml(data, source)


def parse_toml(data: str | bytes, source: str) -> dict[str, Any]:
    """Parse TOML text (or its UTF-8 bytes) into nested dicts.

    Raises:
        InputError: not UTF-8 text, or not TOML, naming ``source``.
    """
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
    except UnicodeDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: {exc}") from None


def build(cls: type[T], table: Any, source: str, where: str = "",
          given: Mapping[str, Any] | None = None) -> T:
    """Make the record ``cls`` from a TOML table, checking every key and value.

    Args:
        cls: a frozen dataclass (deriving from :class:`Checked` to have its checks run).
        table: the parsed table (a dict); a top-level table's entries are sections.
        source: how messages name the file.
        where: the dotted path of ``table`` in the file (``""`` for the whole file).
        given: fields the file does not set (e.g. where it came from).

    Raises:
        InputError: ``source: where.key: problem, got value``.
    """
    record: Any = cls
    given = dict(given or {})
    if not isinstance(table, Mapping):
        raise InputError(f"{source}: {where}: must be a table, got {table!r}")
    hints = _hints(record)
    fields = [f for f in dataclasses.fields(record) if f.name not in given]
    values: dict[str, Any] = dict(given)
    for f in fields:
        path = _join(where, f.name)
        kind = _strip(hints[f.name])
        if f.name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                section = not where and _is_record(kind)
                raise InputError(f"{source}: {path}: missing{' section' if section else ''}")
            continue
        values[f.name] = _coerce(table[f.name], kind, source, path)
    names = [f.name for f in fields]
    for key, value in table.items():
        if key not in names:
            what = "section" if not where and isinstance(value, Mapping | list) else "key"
            raise InputError(f"{source}: {_join(where, key)}: unknown {what}, expected one of "
                             f"{', '.join(names)}")
    try:
        return record(**values)
    except FieldError as exc:
        shown = list(exc.value) if isinstance(exc.value, tuple) else exc.value  # as the file writes it
        raise InputError(f"{source}: {_join(where, exc.field)}: {exc.problem}, got {shown!r}") from None


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _strip(hint: Any) -> Any:
    """The type under ``Annotated`` and ``X | None``."""
    if get_origin(hint) is Annotated:
        hint = get_args(hint)[0]
    if get_origin(hint) in (Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return _strip(args[0])
    return hint


def _is_record(kind: Any) -> bool:
    return isinstance(kind, type) and dataclasses.is_dataclass(kind)


def _coerce(value: Any, kind: Any, source: str, path: str) -> Any:
    """``value`` as the field's type, or an InputError saying what the field must be."""
    if _is_record(kind):
        return build(kind, value, source, path)
    origin, args = get_origin(kind), get_args(kind)
    if origin is tuple and args and _is_record(_strip(args[0])):
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise InputError(f"{source}: {path}: must be an array of tables ([[{path}]]), got {value!r}")
        return tuple(build(_strip(args[0]), v, source, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is tuple:
        items = args[:1] if len(args) == 2 and args[1] is Ellipsis else args
        if not isinstance(value, list) or (len(items) == len(args) and len(value) != len(args)) or \
                not all(_is_a(v, items[0]) for v in value):
            size = "" if len(items) < len(args) else f"{len(args)} "
            raise InputError(f"{source}: {path}: must be a list of {size}{_WORDS[items[0]]}s, got {value!r}")
        if items[0] is float and not all(math.isfinite(v) for v in value):
            raise InputError(f"{source}: {path}: must hold finite numbers only, got {value!r}")
        return tuple(float(v) if items[0] is float else v for v in value)
    if kind is dict or origin is dict:
        if not isinstance(value, Mapping):
            raise InputError(f"{source}: {path}: must be a table, got {value!r}")
        return dict(value)
    if kind not in _WORDS:
        raise TypeError(f"{path}: field type {kind!r} has no reader")  # a bug, not user input
    if not _is_a(value, kind):
        raise InputError(f"{source}: {path}: must be {_ARTICLE[kind]} {_WORDS[kind]}, got {value!r}")
    if kind is float:
        if not math.isfinite(value):
            raise InputError(f"{source}: {path}: must be finite, got {value!r}")
        return float(value)
    return value


def _is_a(value: Any, kind: Any) -> bool:
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


_WORDS = {int: "integer", float: "number", str: "string", bool: "boolean"}
_ARTICLE = {int: "an", float: "a", str: "a", bool: "a"}
