"""Typed key tables for TOML and JSON input: each key names its type and what is allowed.

A table is a dict ``{key: Kind}``; ``check_table`` refuses unknown keys and checks every
key present, so every message is one line that names the file, the key, the value and
what is allowed: ``scene.toml: [camera] width = true: expected an integer from 1 to 8192``.
TOML booleans are never numbers, floats are never integers and strings are never numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ._errors import InputError


def show(v) -> str:
    """A value as the file spells it (TOML/JSON style), shortened to one short line."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, str):
        s = '"' + v.replace('"', '\\"') + '"'
    elif isinstance(v, float):
        s = (
            "nan"
            if math.isnan(v)
            else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
        )
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(show(x) for x in v) + "]"
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{k} = {show(x)}" for k, x in v.items()) + "}"
    else:
        s = repr(v)
    s = " ".join(s.split())
    return s if len(s) <= 60 else s[:57] + "..."


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _interval(lo, hi, lo_open, hi_open) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


class Kind:
    """A key's type: ``check(value)`` returns the value (converted) or raises ``ValueError``
    with no message; ``allowed`` says what is allowed."""

    allowed = ""

    def check(self, v):  # pragma: no cover - every kind overrides it
        raise NotImplementedError


@dataclass(frozen=True)
class Int(Kind):
    lo: int
    hi: int

    @property
    def allowed(self):
        return f"an integer from {self.lo} to {self.hi}"

    def check(self, v):
        if not isinstance(v, int) or isinstance(v, bool) or not (self.lo <= v <= self.hi):
            raise ValueError
        return int(v)


@dataclass(frozen=True)
class Float(Kind):
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    @property
    def allowed(self):
        if self.lo == -math.inf and self.hi == math.inf:
            return "a finite number"
        return f"a number in {_interval(self.lo, self.hi, self.lo_open, self.hi_open)}"

    def check(self, v):
        if not _is_number(v) or not math.isfinite(v):
            raise ValueError
        v = float(v)
        if (
            v < self.lo
            or v > self.hi
            or (self.lo_open and v == self.lo)
            or (self.hi_open and v == self.hi)
        ):
            raise ValueError
        return v


@dataclass(frozen=True)
class Vec(Kind):
    n: int = 3
    lo: float = -math.inf
    hi: float = math.inf
    nonzero: bool = False

    @property
    def allowed(self):
        what = f"a list of {self.n} finite numbers"
        if self.lo != -math.inf or self.hi != math.inf:
            what += f" in {_interval(self.lo, self.hi, False, False)}"
        return what + (", not all zero" if self.nonzero else "")

    def check(self, v):
        if not isinstance(v, list) or len(v) != self.n:
            raise ValueError
        if not all(_is_number(x) and math.isfinite(x) and self.lo <= x <= self.hi for x in v):
            raise ValueError
        if self.nonzero and not any(x != 0 for x in v):
            raise ValueError
        return tuple(float(x) for x in v)


@dataclass(frozen=True)
class Str(Kind):
    """A string; with ``choices``, one of them."""

    choices: tuple[str, ...] | None = None

    @property
    def allowed(self):
        if self.choices is None:
            return "a string"
        return "one of " + ", ".join(f'"{c}"' for c in self.choices)

    def check(self, v):
        if not isinstance(v, str) or (self.choices is not None and v not in self.choices):
            raise ValueError
        return v


@dataclass(frozen=True)
class Path(Kind):
    """A file name (relative paths are resolved by the caller); with ``names``, also one
    of these built-in names, returned as they are."""

    what: str = "a file name"
    names: tuple[str, ...] = ()

    @property
    def allowed(self):
        if not self.names:
            return self.what
        return ", ".join(f'"{c}"' for c in self.names) + f" or {self.what}"

    def check(self, v):
        if not isinstance(v, str) or not v.strip() or "\x00" in v:
            raise ValueError
        return v


@dataclass(frozen=True)
class Bool(Kind):
    allowed = "true or false"

    def check(self, v):
        if not isinstance(v, bool):
            raise ValueError
        return v


@dataclass(frozen=True)
class ListOf(Kind):
    """A non-empty list whose items are all of ``item`` (e.g. ``ListOf(Str())``)."""

    item: Kind
    what: str = ""

    @property
    def allowed(self):
        return f"a non-empty list of {self.what or self.item.allowed}"

    def check(self, v):
        if not isinstance(v, list) or not v:
            raise ValueError
        return [self.item.check(x) for x in v]


@dataclass(frozen=True)
class OneOf(Kind):
    """A value of the first of ``kinds`` that takes it (e.g. an image name or a colour)."""

    kinds: tuple[Kind, ...]

    @property
    def allowed(self):
        return " or ".join(k.allowed for k in self.kinds)

    def check(self, v):
        for kind in self.kinds:
            try:
                return kind.check(v)
            except (ValueError, TypeError):
                pass
        raise ValueError


def check_value(kind: Kind, value, label: str):
    """``kind.check(value)``; an ``InputError`` ``"<label> = <value>: expected <allowed>"``."""
    try:
        return kind.check(value)
    except (ValueError, TypeError):
        raise InputError(f"{label} = {show(value)}: expected {kind.allowed}") from None


def check_table(table, kinds: dict[str, Kind], where: str, sep: str = " ") -> dict:
    """Check a table against its key table; return the checked values of the keys given.

    Arguments
    ---------
    table: the parsed table (must be a dict).
    kinds: key -> ``Kind``; any other key is an error listing the allowed keys.
    where: how messages name the table, e.g. ``"scene.toml: [camera]"``.
    sep: between ``where`` and a key (``" "``; ``"."`` for ``lights[0].color``).
    """
    if not isinstance(table, dict):
        raise InputError(f"{where} = {show(table)}: expected a table of keys")
    unknown = sorted(set(table) - set(kinds))
    if unknown:
        raise InputError(
            f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(kinds))}"
        )
    return {k: check_value(kinds[k], v, f"{where}{sep}{k}") for k, v in table.items()}
