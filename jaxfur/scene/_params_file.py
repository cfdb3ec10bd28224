"""Parameter files (``WetDry.save`` JSON, and a fit's ``params.json``) as the command line
and scenes read them.

Stricter than ``WetDry.from_dict`` (the library's dict form, where a missing field takes the
SPEC dry column): a file gives every ``FurParams`` field in both ``dry`` and ``wet``
(``specular`` may be left out: ``"goldman"``), every value is a number (``Infinity`` only
for ``ni``), and values stay within ``FILE_LIMITS``, beyond which float32 shading
overflows or the fur is no longer fur (README, "Bad input"). A fit's file may also give
``"factors"``: ``{"albedo": [r, g, b], "skin": [r, g, b], "lights": [f0, ...]}``, each key
optional, finite numbers ``>= 0`` (``ColourFactors``: they multiply the scene's albedo, skin
colour and light colours). Messages name the file and the field.
"""

from __future__ import annotations

import math

import numpy as np

from ..io._errors import InputError
from ..io._input import read_json
from ..io._keys import show
from ..model._params import FIELDS, WET_FIELDS, WetDry
from ._factors import ColourFactors

# the "factors" object: key -> its number of values (None: one per scene light, >= 1)
FACTOR_KEYS = {"albedo": 3, "skin": 3, "lights": None}

# field -> the largest value a parameter file may give (the validation's own ranges apply
# too: FurParams documents the lower bounds and the [0, 1] factors).
FILE_LIMITS = {
    "l": 1e3,  # mm
    "rb": 1e2,  # mm
    "rt": 1e2,  # mm
    "D": 1e6,  # hairs / mm^2
    "Kd": 1e3,
    "Ks": 1e3,
    "p": 1e6,
    "Kdskin": 1e3,
    "Ks2": 1e3,
    "p2": 1e6,
    "q2": 1e6,
    "qK": 1e6,
}


# Fields added after files were written: a file may leave them out (then the FurParams
# default: the thesis' model).
# docs/model.md R29, R30, R32, R34, R35, R36
OPTIONAL_FIELDS = ("tint", "shift", "Ks2", "p2", "q2", "qK", "wview")


def _numbers(v) -> np.ndarray | None:
    """A number or a nested list of numbers as float64, else ``None``."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return np.asarray(float(v))
    if isinstance(v, list) and v:
        parts = [_numbers(x) for x in v]
        if any(p is None for p in parts):
            return None
        try:
            return np.asarray(np.stack(parts), np.float64)
        except ValueError:
            return None
    return None


def _check_set(d, where: str) -> None:
    if not isinstance(d, dict):
        raise InputError(f"{where} = {show(d)}: expected an object of FurParams fields")
    unknown = sorted(set(d) - set(FIELDS) - {"specular"})
    if unknown:
        raise InputError(
            f"{where}: unknown field(s) {', '.join(unknown)}; fields: {', '.join(FIELDS)}, specular"
        )
    missing = [f for f in FIELDS if f not in d and f not in OPTIONAL_FIELDS]
    if missing:
        raise InputError(
            f"{where}: missing field(s) {', '.join(missing)}; a parameter file gives every field "
            "(WetDry.save writes them all)"
        )
    if "specular" in d and d["specular"] not in ("goldman", "mirror"):
        raise InputError(
            f'{where}.specular = {show(d["specular"])}: expected "goldman" or "mirror"'
        )
    for f in FIELDS:
        if f not in d:  # an OPTIONAL_FIELDS field
            continue
        v = d[f]
        if f == "ni" and v in ("inf", "Infinity"):
            continue
        a = _numbers(v)
        if a is None:
            raise InputError(f"{where}.{f} = {show(v)}: expected a number (or a list of numbers)")
        if np.isnan(a).any() or (f != "ni" and not np.isfinite(a).all()):
            raise InputError(f"{where}.{f} = {show(v)}: expected finite numbers")
        hi = FILE_LIMITS.get(f, math.inf)
        if (a > hi).any():
            raise InputError(f"{where}.{f} = {show(v)}: above the limit {hi:g} for parameter files")


def _check_factors(d, where: str) -> dict:
    if not isinstance(d, dict):
        raise InputError(
            f"{where} = {show(d)}: expected an object of albedo, skin and lights factors"
        )
    unknown = sorted(set(d) - set(FACTOR_KEYS))
    if unknown:
        raise InputError(
            f"{where}: unknown key(s) {', '.join(unknown)}; keys: {', '.join(FACTOR_KEYS)}"
        )
    out = {}
    for key, n in FACTOR_KEYS.items():
        if key not in d:
            continue
        v = d[key]
        a = _numbers(v)
        want = "[r, g, b] (3 numbers)" if n else "a list of numbers, one per scene light"
        if a is None or a.ndim != 1 or (n is not None and a.size != n):
            raise InputError(f"{where}.{key} = {show(v)}: expected {want}")
        if not (np.isfinite(a) & (np.abs(a) <= np.finfo(np.float32).max)).all():
            raise InputError(f"{where}.{key} = {show(v)}: expected finite numbers (float32)")
        if (a < 0).any():
            raise InputError(f"{where}.{key} = {show(v)}: expected factors >= 0")
        out[key] = tuple(float(x) for x in a)
    return out


def load_fit_params(path, what: str = "") -> tuple[WetDry, ColourFactors | None]:
    """Read a parameter file strictly, with the colour factors of a fit.

    Arguments
    ---------
    path: the JSON file.
    what: how messages name it (``--params``, ``scene.toml: [fur] params``).

    Returns
    -------
    ``(params, factors)``: the ``WetDry`` and the file's ``ColourFactors`` (``None`` when
    it gives no ``"factors"``; its ``source`` names the file). Raises ``InputError`` naming
    the file and the field or key.
    """
    d = read_json(path, what)
    name = f"{what} {path}" if what else str(path)
    if not isinstance(d, dict) or not {"dry", "wet"} <= set(d) <= {"dry", "wet", "factors"}:
        got = ", ".join(sorted(d)) if isinstance(d, dict) else show(d)
        raise InputError(
            f'{name}: expected an object with exactly "dry" and "wet" (and a fit\'s '
            f'optional "factors"), got {got}'
        )
    _check_set(d["dry"], f"{name}: dry")
    _check_set(d["wet"], f"{name}: wet")
    for f in OPTIONAL_FIELDS:  # a wet field given on one side only would default on the other
        if f in WET_FIELDS and (f in d["dry"]) != (f in d["wet"]):
            given, missing = ("dry", "wet") if f in d["dry"] else ("wet", "dry")
            raise InputError(
                f"{name}: {given}.{f} is given but {missing}.{f} is not; {f} varies with "
                "wetness (docs/model.md R33, R34): give it on both sides, or on neither "
                "(its default)"
            )
    factors = None
    if "factors" in d:
        factors = ColourFactors(**_check_factors(d["factors"], f"{name}: factors"), source=name)
    try:
        params = WetDry.from_dict({"dry": d["dry"], "wet": d["wet"]}, where=name)
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise InputError(msg if msg.startswith(name) else f"{name}: {msg}") from None
    return params, factors


def load_params(path, what: str = "") -> WetDry:
    """Read a parameter file strictly (every field, finite, within ``FILE_LIMITS``); its
    colour factors, if any, are checked and left out (``load_fit_params`` returns them).

    Arguments
    ---------
    path: the JSON file.
    what: how messages name it (``--truth``, ``fit NAME: truth``).

    Returns
    -------
    The ``WetDry``. Raises ``InputError`` naming the file and the field.
    """
    return load_fit_params(path, what)[0]
