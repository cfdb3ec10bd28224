"""The unknowns of a fit, their bounds and the default free sets.

An unknown is an ``Unknown`` (a typed key: its ``kind``, the field or channel, the side,
the index); its ``name`` is what reports print: ``dry.Kd`` / ``wet.Kd`` for the wet-varying
fields (``WET_FIELDS``), the bare name (``D``) for a field the SPEC shares between dry and
wet, ``fu[i]`` for a fitted wetness, ``light[i]`` for a light's intensity factor, and
``albedo.r|g|b`` / ``skin.r|g|b`` for the factors of the hair albedo and of the skin colour
(linear unknowns: ``fit`` solves them in closed form inside each LM step, see ``_program``).
The free set a user gives (``free=``) is written in the same names and read by ``unknowns``.

Bounds come from the reparametrisation, so no iterate of any solver leaves the model:
every unknown is ``lo + exp(u)`` (no upper bound; ``lo (1 + exp(u))`` for the strict
``l > rb``) or ``lo + (hi - lo) sigmoid(u)``, and
the bounds of the ordered fields come from the others: ``0 <= rt <= rb < l`` on both sides
(docs/model.md: thesis 3.1.2) and ``-1 <= wmin <= wmax <= 1`` (3.7). The order of
evaluation is ``rb`` (between a fixed ``rt`` and a fixed ``l``), then ``rt = min(rb_dry,
rb_wet) sigmoid(u)``, then ``l = rb (1 + exp(u))``; ``wmax``, then ``wmin``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..model._params import FIELDS, WET_FIELDS, FurParams, WetDry
from ..scene._params_file import FILE_LIMITS

CHANNELS = ("r", "g", "b")
LINEAR = ("albedo", "skin")  # RGB factors that enter the image linearly
KINDS = ("param", "fu", "light") + LINEAR
_NOT_FITTED = ("ni",)  # an integer-like count of the thesis; its range has a hole at inf

# Degeneracy (SPEC 5.1, docs/model.md R27): (rho_reflect, rho_transmit) x c with
# (Kd, Ks) / c gives the same image, so the default frees one scale only: rho_reflect
# stays fixed and rho_transmit gives the ratio.
DEFAULT_FREE = ("l", "rb", "Kd", "Ks", "p", "rho_transmit", "D")


@dataclass(frozen=True)
class Unknown:
    """One unknown of a fit: a typed key (no string parsing), printed as ``name``.

    Arguments
    ---------
    kind
        ``"param"`` (a ``FurParams`` field), ``"fu"`` (a target's wetness), ``"light"``
        (a light's intensity factor), ``"albedo"`` or ``"skin"`` (an RGB factor).
    field
        The ``FurParams`` field of a ``param``; the channel ``r|g|b`` of a factor.
    side
        ``"dry"`` or ``"wet"`` for a wet-varying field, ``""`` for a shared one.
    index
        The target of a ``fu``, the light of a ``light``; ``-1`` otherwise.

    Unknowns order as their names do, so a dict of them flattens (``jax.tree_util``) in the
    order of the printed names.
    """

    kind: str
    field: str = ""
    side: str = ""
    index: int = -1

    @staticmethod
    def param(field: str, side: str = "") -> Unknown:
        """The unknown of ``FurParams`` field ``field`` (``side`` only if it varies wet)."""
        return Unknown("param", field, side if field in WET_FIELDS else "")

    @staticmethod
    def fu(i: int) -> Unknown:
        """The wetness of target ``i``."""
        return Unknown("fu", index=int(i))

    @staticmethod
    def light(i: int) -> Unknown:
        """The intensity factor of light ``i``."""
        return Unknown("light", index=int(i))

    @staticmethod
    def factor(group: str, channel: str) -> Unknown:
        """Channel ``channel`` of the ``albedo`` or ``skin`` factor."""
        return Unknown(group, channel)

    @property
    def name(self) -> str:
        """The printed name (reports, ``params.json``'s companions, error messages)."""
        if self.kind == "param":
            return f"{self.side}.{self.field}" if self.side else self.field
        if self.kind in ("fu", "light"):
            return f"{self.kind}[{self.index}]"
        return f"{self.kind}.{self.field}"

    @property
    def is_param(self) -> bool:
        """A ``FurParams`` field."""
        return self.kind == "param"

    @property
    def is_linear(self) -> bool:
        """An albedo or skin factor (enters the image linearly)."""
        return self.kind in LINEAR

    @property
    def root(self) -> str:
        """The shading root it sets (``model._split``): a shared field reads ``dry.<field>``."""
        if self.kind == "param":
            return f"{self.side or 'dry'}.{self.field}"
        if self.kind == "light":
            return f"I_{self.index}"
        if self.kind == "fu":
            return "fu"
        return self.name

    def __lt__(self, other: Unknown) -> bool:
        return self.name < other.name

    def __str__(self) -> str:
        return self.name


class FreeSetError(ValueError):
    """A free set (``free=``) that cannot be fitted. ``detail`` is the message without the
    argument's name, so that a caller that took the set under another name (the command
    line's ``--params``) can say it in its own words."""

    def __init__(self, detail: str):
        super().__init__(f"free: {detail}")
        self.detail = detail


def default_free(target_kind: str = "render") -> tuple[str, ...]:
    """The free set a fit uses when none is given.

    Arguments
    ---------
    target_kind
        ``render`` (the target is a render of this model): ``DEFAULT_FREE``. ``photo`` (a
        photograph or a strand-level render: what the model did not make): also the surface
        shadow ``rho_surface, wmin, wmax`` (Goldman's hair diffuse has no cosine; the surface
        shadow is what darkens the side away from the light) and its shift with the view
        ``wview`` (R36; starts at ``OFF_AT_ZERO``'s 0.3), the hair albedo and the skin
        colour as RGB factors, and the wet-skin factor ``wet.Kdskin`` when ``Kdskin`` varies
        with wetness, the specular tint ``tint`` (R29), shift ``shift`` (R30) and the
        lobe's back-scattering exponent ``qK`` (R35), the second, white lobe ``Ks2, p2`` and
        its facet exponent ``q2``, dry and wet (R32, R33, R34; ``qK``, ``Ks2`` and ``q2``
        start at ``OFF_AT_ZERO``'s 1, 0.05 and 4 where the start parameters have none), and
        the intensities of the lights but
        the first (``fill_lights``: how strong a photograph's
        lights are relative to each other is seldom known, and the model's and a real coat's
        response to a light differ by the light's angle). One scale only, again: the
        albedo factor takes the diffuse scale, so ``Kd`` is free only wet (``wet.Kd``: the
        darkening); the skin factor takes the skin scale, so ``Kdskin`` is free only wet; the
        first light's intensity stays the scale of both.

    Returns
    -------
    The free set, as names ``unknowns`` reads.
    """
    if target_kind == "render":
        return DEFAULT_FREE
    if target_kind == "photo":
        out = ("l", "rb", "wet.Kd", "Ks", "p", "tint", "shift", "qK", "Ks2", "p2", "q2")
        out += ("rho_transmit", "D")
        out += ("rho_surface", "wmin", "wmax", "wview", "albedo", "skin")
        out += ("wet.Kdskin",) if "Kdskin" in WET_FIELDS else ()
        return out + ("fill_lights",)
    raise ValueError(f"target kind {target_kind!r}: choose 'render' or 'photo'")


def _light_index(name: str) -> int | None:
    """``i`` of the name ``light[i]`` a user wrote, else ``None``."""
    m = re.fullmatch(r"light\[([0-9]+)\]", name)
    return int(m.group(1)) if m else None


def unknowns(free, n_lights: int | None = None) -> list[Unknown]:
    """The unknowns of a free set.

    Arguments
    ---------
    free
        Names: a field (``Kd`` gives ``dry.Kd, wet.Kd`` for a wet-varying field, ``D`` for
        a shared one), one side of a wet-varying field (``wet.Kd``), ``albedo`` or ``skin``
        (three RGB factors each), ``light[i]``, ``lights`` (every light's intensity
        factor) or ``fill_lights`` (every light's but the first: the first's scale is the
        albedo's and the skin's, which carry the image's scale with every light free).
    n_lights
        The scene's number of lights, if known (``lights`` then gives one factor per light,
        and ``light[i]`` is checked against it).

    Returns
    -------
    The ``Unknown``s, in the order given. A name that cannot be fitted, a light the scene
    does not have or an unknown given twice raises ``FreeSetError``.
    """
    out = []
    fittable = [f for f in FIELDS if f not in _NOT_FITTED]
    for name in free:
        side, _, field = name.rpartition(".")
        light = _light_index(name)
        if name in LINEAR:
            out += [Unknown.factor(name, c) for c in CHANNELS]
        elif name == "lights":  # without n_lights (a check before the scene is read): one
            out += [Unknown.light(i) for i in range(1 if n_lights is None else n_lights)]
        elif name == "fill_lights":  # every light but the first; none before the scene is read
            out += [Unknown.light(i) for i in range(1, n_lights or 1)]
        elif light is not None:
            if n_lights is not None and light >= n_lights:
                raise FreeSetError(f"{name!r}: the scene has {n_lights} light(s)")
            out.append(Unknown.light(light))
        elif side in ("dry", "wet") and field in WET_FIELDS:
            out.append(Unknown("param", field, side))
        elif not side and name in fittable:
            sides = ("dry", "wet") if name in WET_FIELDS else ("",)
            out += [Unknown("param", name, s) for s in sides]
        else:
            allowed = fittable + [f"dry.X / wet.X for X in {list(WET_FIELDS)}"]
            raise FreeSetError(
                f"{name!r} cannot be fitted; choose from {allowed}, albedo, skin, "
                "light[i], lights or fill_lights"
            )
    if len(set(out)) != len(out):
        raise FreeSetError(f"an unknown is given twice ({', '.join(free)})")
    return out


def _base_value(base: WetDry, key: Unknown) -> float:
    side = base.wet if key.side == "wet" else base.dry
    return float(np.asarray(getattr(side, key.field), np.float64))


_INSIDE = 1e-3  # a start on a bound moves this far inside (relative to the interval): the
# slope of sigmoid/exp vanishes at a bound, and a solver could never leave it
_POSITIVE = {"l", "rb", "rt", "D", "Kd", "Ks", "p", "Kdskin", "Ks2", "p2", "q2", "qK"}
# Free fields whose term is off at 0 (and a start of 0 would sit on the bound exp(u) never
# leaves): a start of 0 starts here instead. Ks2 (R32): the second lobe at a tenth of a
# typical fitted Ks; q2 (R34): a facet factor at half its peak 47 degrees from N (the
# strand references' fits end at 4-190); qK (R35): the lobe at (1 + K)^2/4, f_dir's own
# back-scattering once more; wview (R36): the terminator moved by 0.3 at a grazing view
# (the strand references' fits end at 0.14-0.4).
OFF_AT_ZERO = {"Ks2": 0.05, "q2": 4.0, "qK": 1.0, "wview": 0.3}
_INTERVALS = {"shift": (-1.0, 1.0)}  # FurParams' range; every other bounded field's is [0, 1]
# The largest value a fit gives an unbounded field: just under the parameter files' limit
# (scene/_params_file.FILE_LIMITS), which float32 rounding must not cross.
_FILE_CAP = {f: v * (1 - 1e-5) for f, v in FILE_LIMITS.items()}


@dataclass(frozen=True)
class Min:
    """A bound that is the smaller of two (an ``Unknown`` computed before, or a number)."""

    a: object
    b: object


def _bounds_plan(keys, base: WetDry):
    """For each free parameter in evaluation order: ``(unknown, lo, hi)`` where ``lo`` and
    ``hi`` are a number, an ``Unknown`` computed before, or a ``Min`` of two."""
    free = set(keys)
    P = Unknown.param

    def val(key):  # the free unknown itself, or its fixed number
        return key if key in free else _base_value(base, key)

    plan = []
    rt = P("rt")
    for side in ("dry", "wet"):
        rb, l = P("rb", side), P("l", side)
        if rb in free:
            lo = 0.0 if rt in free else _base_value(base, rt)
            hi = math.inf if l in free else _base_value(base, l)
            plan.append((rb, lo, hi))
    if rt in free:
        plan.append((rt, 0.0, Min(val(P("rb", "dry")), val(P("rb", "wet")))))
    for side in ("dry", "wet"):
        if P("l", side) in free:
            plan.append((P("l", side), val(P("rb", side)), math.inf))
    wmin, wmax = P("wmin"), P("wmax")
    if wmax in free:
        plan.append((wmax, -1.0 if wmin in free else _base_value(base, wmin), 1.0))
    if wmin in free:
        plan.append((wmin, -1.0, val(wmax)))
    done = {p[0] for p in plan}
    for k in keys:
        if k in done or not k.is_param:
            continue
        if k.field in _POSITIVE:
            plan.append((k, 0.0, math.inf))
        else:
            plan.append((k, *_INTERVALS.get(k.field, (0.0, 1.0))))
    return plan


def bounds_plan(keys, base: WetDry) -> list:
    """The evaluation order and bounds of every unknown (see the module doc).

    Arguments
    ---------
    keys
        The ``Unknown``s.
    base
        The parameters the fixed fields take (the bounds of the ordered fields read them).

    Returns
    -------
    ``[(unknown, lo, hi), ...]`` in evaluation order: ``lo`` and ``hi`` are numbers, an
    ``Unknown`` evaluated before, or a ``Min`` of two.
    """
    plan = _bounds_plan([k for k in keys if k.is_param], base)
    for k in keys:
        if k.kind == "fu":
            plan.append((k, 0.0, 1.0))
        elif k.kind == "light" or k.is_linear:
            plan.append((k, 0.0, math.inf))
    return plan


def _resolve(b, values, xp):
    if isinstance(b, Min):
        return xp.minimum(_resolve(b.a, values, xp), _resolve(b.b, values, xp))
    if isinstance(b, Unknown):
        return values[b]
    return b


def _strict(key: Unknown) -> bool:
    """An unknown whose lower bound must be exceeded strictly: the length, over the base
    radius (``l > rb``)."""
    return key.is_param and key.field == "l"


# The sigmoid's argument stays in [-U_UNIT, U_UNIT] and a strict gap above its bound at
# least exp(-U_UNIT) relative: both stay distinct from their bounds in float32 (3e-7 is
# 2.5 ulp), so no iterate rounds onto a strict bound (rb = l) and fails FurParams' checks.
U_UNIT = 15.0


def natural(y: dict, plan, xp=np) -> dict:
    """Unconstrained coordinates to natural values, through the bounds.

    Arguments
    ---------
    y
        ``{Unknown: u}`` for every unknown of ``plan``.
    plan
        ``bounds_plan``'s.
    xp
        ``jax.numpy`` inside a compiled program, ``numpy`` on the host.

    Returns
    -------
    ``{Unknown: value}`` in plan order.
    """
    out = {}
    for key, lo, hi in plan:
        lo_v, hi_v = _resolve(lo, out, xp), _resolve(hi, out, xp)
        u = y[key]
        if isinstance(hi, (int, float)) and math.isinf(hi):
            # at most the parameter files' limit (a fit's params.json is always readable:
            # a value held there is reported as a runaway, on_bounds)
            cap = _FILE_CAP.get(key.field, math.inf) if key.is_param else math.inf
            if _strict(key):  # l = rb (1 + exp(u)): a relative gap
                top = 80.0 if math.isinf(cap) else xp.log(xp.maximum(cap / lo_v - 1, 1e-30))
                out[key] = lo_v * (1 + xp.exp(xp.minimum(xp.clip(u, -U_UNIT, 80.0), top)))
            else:  # a positive normal float32 above lo
                top = 80.0 if math.isinf(cap) else xp.log(xp.maximum(cap - lo_v, 1e-30))
                out[key] = lo_v + xp.exp(xp.minimum(xp.clip(u, -80.0, 80.0), top))
        else:
            out[key] = lo_v + (hi_v - lo_v) / (1 + xp.exp(-xp.clip(u, -U_UNIT, U_UNIT)))
    return out


def unconstrained(values: dict, plan) -> dict:
    """Natural values to unconstrained coordinates: the inverse of ``natural``.

    Arguments
    ---------
    values
        ``{Unknown: value}`` (host, float64) for every unknown of ``plan``. A value on (or
        outside) a bound moves ``_INSIDE`` of its interval inside.
    plan
        ``bounds_plan``'s.

    Returns
    -------
    ``{Unknown: u}`` (Python floats).
    """
    out, nat = {}, {}
    for key, lo, hi in plan:
        lo_v, hi_v = float(_resolve(lo, nat, np)), float(_resolve(hi, nat, np))
        v = float(values[key])
        if math.isinf(hi_v) and _strict(key):
            g = max((v - lo_v) / lo_v, _INSIDE)
            out[key] = math.log(g)
            nat[key] = lo_v * (1 + g)
        elif math.isinf(hi_v):
            span = max(abs(v - lo_v), abs(lo_v), 1e-12)
            d = max(v - lo_v, _INSIDE * span)
            out[key] = math.log(d)
            nat[key] = lo_v + d
        else:
            t = min(max((v - lo_v) / (hi_v - lo_v), _INSIDE), 1 - _INSIDE)
            out[key] = math.log(t) - math.log1p(-t)
            nat[key] = lo_v + (hi_v - lo_v) * t
    return out


def start_values(keys, base: WetDry, fus=None, linear_start=None) -> dict:
    """The natural start value of every unknown.

    Arguments
    ---------
    keys
        The ``Unknown``s.
    base
        The start parameters.
    fus
        The given wetness of each target (read by the ``fu`` unknowns).
    linear_start
        ``{Unknown: value}`` of the albedo, skin and light factors (default 1).

    Returns
    -------
    ``{Unknown: value}`` (Python floats).
    """
    out = {}
    for k in keys:
        if k.kind == "fu":
            out[k] = float(fus[k.index])
        elif k.kind == "light" or k.is_linear:
            out[k] = 1.0 if linear_start is None else float(linear_start.get(k, 1.0))
        else:
            out[k] = _base_value(base, k)
            if out[k] == 0 and k.field in OFF_AT_ZERO:
                out[k] = OFF_AT_ZERO[k.field]
    return out


def to_params(values: dict, base: WetDry) -> WetDry:
    """The parameters: natural values of the ``param`` unknowns of ``values`` on top of
    ``base`` (values may be traced; the other unknowns are ignored).

    Arguments
    ---------
    values
        ``{Unknown: value}``.
    base
        The parameters the fixed fields keep.

    Returns
    -------
    A ``WetDry``.
    """
    dry, wet = {}, {}
    for k, v in values.items():
        if not k.is_param:
            continue
        if k.side != "wet":
            dry[k.field] = v
        if k.side != "dry":
            wet[k.field] = v
    return WetDry(base.dry.replace(**dry), base.wet.replace(**wet))


def to_params_checked(values: dict, base: WetDry) -> WetDry:
    """``to_params`` on the host, validated as ``FurParams``.

    Arguments
    ---------
    values
        ``{Unknown: value}`` (natural).
    base
        The parameters the fixed fields keep.

    Returns
    -------
    A ``WetDry`` of checked ``FurParams``; a ``ValueError`` names the field when an
    iterate has left what float can represent.
    """
    wd = to_params({k: float(v) for k, v in values.items()}, base)
    return WetDry(FurParams(**wd.dry.to_dict()), FurParams(**wd.wet.to_dict()))


def dnatural_du(y: dict, plan) -> np.ndarray:
    """``d natural / d u`` on the host by central differences in float64 (the ordered
    bounds couple the unknowns: ``l = rb + exp(u)``).

    Arguments
    ---------
    y
        ``{Unknown: u}`` for every unknown of ``plan``.
    plan
        ``bounds_plan``'s.

    Returns
    -------
    ``(k, k)``, unknowns in ``plan`` order.
    """
    keys = [p[0] for p in plan]
    u = {k: np.float64(y[k]) for k in keys}
    out = np.zeros((len(keys), len(keys)))
    for j, kj in enumerate(keys):
        h = 1e-6 * max(1.0, abs(u[kj]))
        up = natural({**u, kj: u[kj] + h}, plan)
        dn = natural({**u, kj: u[kj] - h}, plan)
        out[:, j] = [(up[k] - dn[k]) / (2 * h) for k in keys]
    return out


def on_bounds(y: dict, plan, start: dict) -> dict:
    """Unknowns that settled on a bound. On a bound: within ``1e-3`` of the interval
    (relative), where the slope of the sigmoid or the exponential has all but vanished;
    ``runaway``: an unbounded unknown above 1000x its start's distance from its lower bound
    (``p`` -> 2e5, ``Ks`` -> 1e3) or held at the parameter files' limit (``natural``'s cap,
    which for a start of 1 or more lies below that distance).

    Arguments
    ---------
    y
        ``{Unknown: u}``: the unconstrained point.
    plan
        ``bounds_plan``'s.
    start
        ``{Unknown: value}``: the natural start values.

    Returns
    -------
    ``{Unknown: "lower" | "upper" | "runaway"}``.
    """
    nat = natural({k: np.float64(v) for k, v in y.items()}, plan)
    out = {}
    for key, lo, hi in plan:
        lo_v, hi_v = float(_resolve(lo, nat, np)), float(_resolve(hi, nat, np))
        v = float(nat[key])
        if math.isinf(hi_v):
            d0 = max(abs(start[key] - lo_v), 1e-12)
            cap = _FILE_CAP.get(key.field, math.inf) if key.is_param else math.inf
            if v - lo_v <= 1e-3 * d0:
                out[key] = "lower"
            elif v - lo_v >= 1e3 * d0 or v >= cap * (1 - 1e-3):
                out[key] = "runaway"
        else:
            t = (v - lo_v) / (hi_v - lo_v)
            if t <= 1e-3:
                out[key] = "lower"
            elif t >= 1 - 1e-3:
                out[key] = "upper"
    return out
