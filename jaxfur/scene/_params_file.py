"""Parameter files (``WetDry.save`` JSON) as the command line and scenes read them.

Stricter than ``WetDry.from_dict`` (the library's dict form, where a missing field takes the
SPEC dry column): a file gives every ``FurParams`` field in both ``dry`` and ``wet``
(``specular`` may be left out: ``"goldman"``), every value is a number (``Infinity`` only
for ``ni``), and values stay within ``FILE_LIMITS``, beyond which float32 shading
overflows or the fur is no longer fur (README, "Bad input"). Messages name the file and
the field.
"""

from __future__ import annotations

import math

import numpy as np

from ..io._errors import InputError
from ..io._input import read_json
from ..io._keys import show
from ..model._params import FIELDS, WetDry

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
}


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
    missing = [f for f in FIELDS if f not in d]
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


def load_params(path, what: str = "") -> WetDry:
    """Read a parameter file strictly (every field, finite, within ``FILE_LIMITS``).

    Arguments
    ---------
    path: the JSON file.
    what: how messages name it (``--params``, ``scene.toml: [fur] params``).

    Returns
    -------
    The ``WetDry``. Raises ``InputError`` naming the file and the field.
    """
    d = read_json(path, what)
    name = f"{what} {path}" if what else str(path)
    if not isinstance(d, dict) or set(d) != {"dry", "wet"}:
        got = ", ".join(sorted(d)) if isinstance(d, dict) else show(d)
        raise InputError(f'{name}: expected an object with exactly "dry" and "wet", got {got}')
    _check_set(d["dry"], f"{name}: dry")
    _check_set(d["wet"], f"{name}: wet")
    try:
        return WetDry.from_dict(d, where=name)
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise InputError(msg if msg.startswith(name) else f"{name}: {msg}") from None
