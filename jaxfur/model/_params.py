"""Fur parameters (SPEC 1), the dry/wet pair and the wetness function (3.20).

``FurParams`` is an equinox Module whose fields are JAX arrays: scalars for a uniform fur,
or any shape that broadcasts against the image (``(h, w)`` for per-pixel parameters after a
texture lookup). Construction validates concrete values and names the offending field and
the allowed range; traced values (inside ``jit``/``grad``) are not inspected.
"""

from __future__ import annotations

import dataclasses
import json
import math

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array, Float

from ..io._atomic import write_atomic
from ..io._errors import InputError
from ..io._input import read_json
from ._concrete import as_float as _as_float
from ._concrete import concrete

Scalar = Float[Array, "*#hw"]

# Parameters the wetness function (3.20) varies; all others are shared by dry and wet. The
# first five are thesis 3.2.1's; Kdskin (wet skin may darken), the second lobe's Ks2 and
# p2 (a wet cuticle reflects sharper) and its facet exponent q2 (wet hair lies flatter)
# are jaxfur's extensions, wet = dry by default (docs/model.md R28, R33, R34).
WET_FIELDS = ("l", "rb", "Kd", "Ks", "p", "Kdskin", "Ks2", "p2", "q2")
# SPEC 1 / Table 4.2: wet = dry x ratio (l +2 %, rb +20 %, Kd -30 %, Ks +30 %, p -27 %).
WET_RATIOS = {
    "l": 1.02,
    "rb": 1.20,
    "Kd": 0.70,
    "Ks": 1.30,
    "p": 0.73,
    "Kdskin": 1.0,
    "Ks2": 1.0,
    "p2": 1.0,
    "q2": 1.0,
}
FIELDS = (
    "l",
    "rb",
    "rt",
    "D",
    "ni",
    "Kd",
    "Ks",
    "p",
    "rho_reflect",
    "rho_transmit",
    "rho_surface",
    "wmin",
    "wmax",
    "s",
    "Kdskin",
    "tint",
    "shift",
    "Ks2",
    "p2",
    "q2",
    "qK",
    "wview",
)

# field -> (low, high, low inclusive, high inclusive, human description)
_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "l": (0.0, math.inf, False, False, "hair length in mm, > 0 (and > rb)"),
    "rb": (0.0, math.inf, False, False, "base radius in mm, > 0"),
    "rt": (0.0, math.inf, True, False, "tip radius in mm, >= 0 (and <= rb)"),
    "D": (0.0, math.inf, True, False, "density in hairs/mm^2, >= 0"),
    "ni": (1.0, math.inf, True, True, "hairs per reference region, >= 1 (inf = Poisson limit)"),
    "Kd": (0.0, math.inf, True, False, "hair diffuse coefficient, >= 0"),
    "Ks": (0.0, math.inf, True, False, "hair specular coefficient, >= 0"),
    "p": (0.0, math.inf, False, False, "specular exponent, > 0"),
    "rho_reflect": (0.0, 1.0, True, True, "forward scattering factor in [0, 1]"),
    "rho_transmit": (0.0, 1.0, True, True, "backward scattering factor in [0, 1]"),
    "rho_surface": (0.0, 1.0, True, True, "surface-shadow weight in [0, 1]"),
    "wmin": (-1.0, 1.0, True, True, "shadow start cosine in [-1, 1] (and <= wmax)"),
    "wmax": (-1.0, 1.0, True, True, "shadow end cosine in [-1, 1] (and >= wmin)"),
    "s": (0.0, 1.0, True, True, "hair-on-hair shadow density in [0, 1]"),
    "Kdskin": (0.0, math.inf, True, False, "skin diffuse coefficient, >= 0"),
    "tint": (0.0, 1.0, True, True, "specular tint in [0, 1] (0: a white lobe)"),
    "shift": (-1.0, 1.0, True, True, "specular lobe shift in [-1, 1] (0: none)"),
    "Ks2": (0.0, math.inf, True, False, "second (white) lobe's coefficient, >= 0 (0: none)"),
    "p2": (0.0, math.inf, False, False, "second lobe's exponent, > 0"),
    "q2": (0.0, math.inf, True, False, "second lobe's facet exponent, >= 0 (0: none)"),
    "qK": (0.0, math.inf, True, False, "first lobe's exponent of (1 + K)/2, >= 0 (0: none)"),
    "wview": (0.0, 1.0, True, True, "surface shadow's shift with the view, in [0, 1] (0: none)"),
}


def _param(default: float):
    return eqx.field(default=default, converter=_as_float)


def _check_range(name: str, value: np.ndarray) -> None:
    low, high, low_inc, high_inc, what = _RANGES[name]
    if np.isnan(value).any():
        raise ValueError(f"FurParams.{name} is NaN; allowed: {what}")
    v = value[np.isfinite(value)] if name == "ni" else value
    if name != "ni" and not np.isfinite(value).all():
        raise ValueError(
            f"FurParams.{name} = {value.flat[np.argmax(~np.isfinite(value))]}; allowed: {what}"
        )
    bad_low = v < low if low_inc else v <= low
    bad_high = v > high if high_inc else v >= high
    bad = bad_low | bad_high
    if bad.any():
        raise ValueError(f"FurParams.{name} = {v[bad].flat[0]:g} is out of range; allowed: {what}")


class FurParams(eqx.Module):
    """The reference hair of one region (SPEC 1); defaults are the SPEC dry column.

    ``specular`` selects the sign of the specular lobe: ``"mirror"`` (the default, SPEC
    revision 2) is LeBlanc's ``cos(phi + theta - pi)`` of the thesis' chapter 2 (peak on the
    mirror cone ``T.E = -T.L``), ``"goldman"`` is (3.2) as printed (peak where ``T.E = T.L``,
    a retro-reflection with away-pointing vectors; docs/model.md R3). It is static: changing
    it changes the traced program, not a value.

    Arguments
    ---------
    l, rb, rt, D, ni
        Hair length (mm), base and tip radius (mm), density (hairs per mm²), hairs in the
        reference region (``inf``: the Poisson limit) (SPEC 1, 3.14).
    Kd, Ks, p
        Diffuse and specular coefficients and the specular exponent of the hair (3.1-3.2).
    rho_reflect, rho_transmit
        The directional attenuation's reflect and transmit factors (3.4).
    rho_surface, wmin, wmax
        Self-shadowing of the surface and its smoothstep window (3.6).
    s
        Hair-on-hair shadow (3.18).
    Kdskin
        Diffuse coefficient of the skin (3.16).
    tint
        How much of the specular lobe takes the albedo's colour: its colour is
        ``(1 - tint) + tint albedo`` (jaxfur's extension of 3.8, docs/model.md R29; 0, the
        default, is the thesis' white lobe).
    shift
        Tilt of the tangent the specular lobe sees, ``T_s = normalize(T + shift N)``: the
        cuticle's scales tilt the reflecting surface, which moves the highlight along the
        hair (jaxfur's extension, docs/model.md R30; 0, the default, is the thesis' lobe).
    Ks2, p2
        A second specular lobe, white and sharp, that ``f_dir`` leaves alone:
        ``w_hair f_surface Ks2 max(0, base)^p2`` of the unshifted tangent, a light (the
        strands' primary reflection beside the broad, coloured lobe; jaxfur's extension,
        docs/model.md R32; ``Ks2 = 0``, the default, is the thesis' model).
    q2
        The second lobe's facet exponent: the lobe is weighted by ``((1 + n.N) / 2)^q2``,
        ``n`` the normal of the fibre's facet that mirrors ``L`` into ``E``: a reflection
        off a fibre's side that faces the skin is hidden by the fibres around it
        (docs/model.md R34; 0, the default, weighs every facet alike: R32's lobe).
    qK
        The first lobe's exponent of ``(1 + K) / 2``, ``K`` the dihedral cosine (3.4): the
        lobe times ``((1 + K) / 2)^qK``, which gathers it toward back-scattering (the eye and
        the light on one side of the hair) beyond ``f_dir``'s linear blend (docs/model.md
        R35; 0, the default, is the thesis' lobe).
    wview
        The surface shadow's shift with the view: (3.6, 3.7) read at
        ``N.L + wview (1 - clamp(N.E, 0, 1))`` instead of ``N.L``. The hair seen at a grazing
        view is the coat's outer layer, which stands above the body and sees the light past
        the skin's terminator (docs/model.md R36; 0, the default, is the thesis' shadow).
    specular
        ``"mirror"`` or ``"goldman"`` (static).

    Every value field is a scalar (a Python number or a 0-d array). Concrete values are
    checked at construction (each field's range, ``l > rb >= rt``, ``wmin <= wmax``); a
    ``ValueError`` names the field, the value and what is allowed. Traced values are not.
    """

    l: Scalar = _param(2.40)  # hair length, mm
    rb: Scalar = _param(0.30)  # base radius, mm (Table 4.2 as printed, SPEC revision 2)
    rt: Scalar = _param(0.15)  # tip radius, mm (rb / 2, docs/model.md R14)
    D: Scalar = _param(5.0)  # density, hairs / mm^2 (= 500 / cm^2, Table 4.1)
    ni: Scalar = _param(10.0)  # hairs in the reference region
    Kd: Scalar = _param(1.00)
    Ks: Scalar = _param(0.15)
    p: Scalar = _param(10.0)
    rho_reflect: Scalar = _param(1.00)
    rho_transmit: Scalar = _param(0.02)
    rho_surface: Scalar = _param(0.5)
    wmin: Scalar = _param(-0.1)
    wmax: Scalar = _param(0.3)
    s: Scalar = _param(0.5)
    Kdskin: Scalar = _param(1.00)
    tint: Scalar = _param(0.0)  # coloured share of the specular lobe (R29)
    shift: Scalar = _param(0.0)  # tilt of the lobe's tangent toward N (R30)
    Ks2: Scalar = _param(0.0)  # the second, white lobe's coefficient (R32)
    p2: Scalar = _param(80.0)  # ... and its exponent
    q2: Scalar = _param(0.0)  # ... and its facet exponent (R34)
    qK: Scalar = _param(0.0)  # the first lobe's exponent of (1 + K)/2 (R35)
    wview: Scalar = _param(0.0)  # the surface shadow's shift with the view (R36)
    specular: str = eqx.field(default="mirror", static=True)  # "mirror" | "goldman"

    def __check_init__(self):
        if self.specular not in ("goldman", "mirror"):
            raise ValueError(
                f"FurParams.specular = {self.specular!r}; allowed: 'goldman' or 'mirror'"
            )
        values = {}
        for name in FIELDS:
            v = concrete(getattr(self, name))
            if v is not None:
                _check_range(name, v)
                values[name] = v
        _check_order(
            values, "rt", "rb", "rt <= rb (thesis 3.1.2: tip no wider than base)", strict=False
        )
        _check_order(
            values, "rb", "l", "l > rb (thesis 3.1.2: hairs longer than wide)", strict=True
        )
        _check_order(values, "wmin", "wmax", "wmin <= wmax (3.7)", strict=False)

    # -- conveniences -------------------------------------------------------------------
    def replace(self, **changes) -> FurParams:
        unknown = set(changes) - set(FIELDS) - {"specular"}
        if unknown:
            raise ValueError(f"FurParams has no field(s) {sorted(unknown)}; fields: {FIELDS}")
        kw = {name: getattr(self, name) for name in FIELDS}
        kw["specular"] = self.specular
        kw.update(changes)
        return FurParams(**kw)

    def astype(self, dtype) -> FurParams:
        return jax.tree_util.tree_map(lambda x: x.astype(dtype), self)

    def to_dict(self) -> dict:
        out = {}
        for name in FIELDS:
            v = np.asarray(getattr(self, name), dtype=np.float64)
            out[name] = float(v) if v.ndim == 0 else v.tolist()
        out["specular"] = self.specular
        return out

    @classmethod
    def from_dict(cls, d: dict, where: str = "FurParams") -> FurParams:
        if not isinstance(d, dict):
            raise ValueError(
                f"{where}: expected an object of FurParams fields, got {type(d).__name__}"
            )
        unknown = set(d) - set(FIELDS) - {"specular"}
        if unknown:
            raise ValueError(
                f"{where}: unknown field(s) {sorted(unknown)}; "
                f"allowed: {list(FIELDS)} and 'specular'"
            )
        kw = {k: (math.inf if v in ("inf", "Infinity") else v) for k, v in d.items()}
        return cls(**kw)


def _check_order(values, lo: str, hi: str, rule: str, strict: bool) -> None:
    if lo not in values or hi not in values:
        return
    a, b = np.broadcast_arrays(values[lo], values[hi])
    bad = a >= b if strict else a > b
    if bad.any():
        i = np.argmax(bad)
        raise ValueError(
            f"FurParams.{lo} = {a.flat[i]:g} and FurParams.{hi} = {b.flat[i]:g} violate {rule}"
        )


def dry_defaults() -> dict[str, float]:
    """The SPEC dry column: ``FurParams``'s defaults as Python numbers, by field."""
    return {f.name: f.default for f in dataclasses.fields(FurParams) if f.name in FIELDS}


def check_fu(fu, where: str = "fu"):
    """Validate a wetness factor: ValueError if concrete and outside [0, 1], else error_if."""
    fu = _as_float(fu)
    v = concrete(fu)
    if v is not None:
        if not np.isfinite(v).all() or (v < 0).any() or (v > 1).any():
            bad = v[~(np.isfinite(v) & (v >= 0) & (v <= 1))].flat[0]
            raise ValueError(f"{where} = {bad:g} is outside [0, 1] (0 = dry, 1 = fully wet)")
        return fu
    return eqx.error_if(
        fu, ~((fu >= 0) & (fu <= 1)), f"{where} outside [0, 1] (0 = dry, 1 = fully wet)"
    )


class WetDry(eqx.Module):
    """Dry and fully-wet parameter sets; ``at(fu)`` is the wetness function (3.20).

    Only ``WET_FIELDS`` (``l, rb, Kd, Ks, p``, ``Kdskin`` and the second lobe's ``Ks2, p2,
    q2``: docs/model.md R28, R33, R34) vary with wetness; every other
    field is shared (the SPEC ties them), so ``wet`` must agree with ``dry`` on those.

    Arguments
    ---------
    dry
        The ``FurParams`` at ``fu = 0``.
    wet
        The ``FurParams`` at ``fu = 1`` (same ``specular``; shared fields equal to ``dry``'s).
    """

    dry: FurParams
    wet: FurParams

    def __check_init__(self):
        if self.dry.specular != self.wet.specular:
            raise ValueError(
                f"WetDry: dry.specular = {self.dry.specular!r} but wet.specular = "
                f"{self.wet.specular!r}; the convention is shared"
            )
        for name in FIELDS:
            if name in WET_FIELDS:
                continue
            a, b = concrete(getattr(self.dry, name)), concrete(getattr(self.wet, name))
            if a is not None and b is not None and not np.array_equal(*np.broadcast_arrays(a, b)):
                raise ValueError(
                    f"WetDry: field {name} differs between dry ({a.flat[0]:g}) and wet "
                    f"({b.flat[0]:g}); only {WET_FIELDS} vary with wetness (3.20)"
                )

    @classmethod
    def default(cls) -> WetDry:
        """The SPEC dry and wet columns (thesis Tables 4.1 and 4.2)."""
        return cls.from_dry()

    @classmethod
    def from_dry(cls, specular: str | None = None, wet=None, **dry: float) -> WetDry:
        """A dry set and its wet set by the SPEC ratios (``WET_RATIOS``).

        Arguments
        ---------
        specular
            The lobe form (default: ``FurParams``'s).
        wet
            Wet values (a dict by field of ``WET_FIELDS``) that replace the ratio's: a
            thesis table's own numbers.
        **dry
            Dry values (Python numbers) that replace the SPEC dry column's.

        Returns
        -------
        The ``WetDry``: each wet field of ``WET_FIELDS`` is ``dry x ratio`` (in float64,
        rounded to 12 decimals, so 0.15 x 1.3 is 0.195) unless ``wet`` gives it; the other
        fields are shared.
        """
        wet = dict(wet or {})
        unknown = set(wet) - set(WET_FIELDS)
        if unknown:
            raise ValueError(f"WetDry.from_dry: wet {sorted(unknown)} not in {WET_FIELDS}")
        d = dry_defaults() | dry
        w = d | {name: round(float(d[name]) * WET_RATIOS[name], 12) for name in WET_FIELDS}
        kw = {} if specular is None else {"specular": specular}
        return cls(FurParams(**d, **kw), FurParams(**(w | wet), **kw))

    def at(self, fu) -> FurParams:
        """``V_p = V_dry + fu (V_wet - V_dry)`` for ``WET_FIELDS`` (3.20).

        ``fu`` is a scalar or any shape broadcasting against the parameters (a per-pixel
        local wetness from a wetness map); it must lie in [0, 1].
        """
        return self.interpolate(check_fu(fu))

    def interpolate(self, fu) -> FurParams:
        """``at(fu)`` without the range check, for callers that validated ``fu``."""
        changes = {
            name: getattr(self.dry, name) + fu * (getattr(self.wet, name) - getattr(self.dry, name))
            for name in WET_FIELDS
        }
        return self.dry.replace(**changes)

    def astype(self, dtype) -> WetDry:
        return WetDry(self.dry.astype(dtype), self.wet.astype(dtype))

    # -- JSON: {"dry": {...}, "wet": {...}} ---------------------------------------------
    def to_dict(self) -> dict:
        return {"dry": self.dry.to_dict(), "wet": self.wet.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, where: str = "params") -> WetDry:
        if not isinstance(d, dict) or set(d) != {"dry", "wet"}:
            keys = sorted(d) if isinstance(d, dict) else type(d).__name__
            raise ValueError(
                f"{where}: expected an object with exactly 'dry' and 'wet', got {keys}"
            )
        return cls(
            FurParams.from_dict(d["dry"], f"{where}.dry"),
            FurParams.from_dict(d["wet"], f"{where}.wet"),
        )

    def save(self, path) -> None:
        """Write the JSON atomically (a temporary file renamed over ``path``)."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=True)

        def write(tmp):
            with open(tmp, "w") as f:
                f.write(text + "\n")

        write_atomic(path, write)

    @classmethod
    def load(cls, path) -> WetDry:
        """Read a ``save`` file (through ``jaxfur.io``); a missing field takes its default,
        as in ``from_dict`` (the command line reads files strictly: scene/_params_file.py)."""
        try:
            d = read_json(path)
        except InputError as e:
            raise InputError(f"cannot read parameter file: {e}") from None
        try:
            return cls.from_dict(d, where=str(path))
        except (TypeError, ValueError) as e:
            raise ValueError(str(e) if str(path) in str(e) else f"{path}: {e}") from None
