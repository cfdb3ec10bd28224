"""The unknowns of a fit, their bounds and the default free sets.

Keys: ``dry.Kd`` / ``wet.Kd`` for the wet-varying fields (``WET_FIELDS``), the bare name
(``D``) for a field the SPEC shares between dry and wet, ``fu[i]`` for a fitted wetness,
``light[i]`` for a light's intensity factor, and ``albedo.r|g|b`` / ``skin.r|g|b`` for
the factors of the hair albedo and of the skin colour (linear unknowns: ``fit`` solves them
in closed form inside each LM step, see ``_program``).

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

import numpy as np

from ..model._params import FIELDS, WET_FIELDS, FurParams, WetDry

CHANNELS = ("r", "g", "b")
LINEAR = ("albedo", "skin")  # RGB factors that enter the image linearly
_NOT_FITTED = ("ni",)  # an integer-like count of the thesis; its range has a hole at inf

# Degeneracy (SPEC 5.1, docs/model.md R27): (rho_reflect, rho_transmit) x c with
# (Kd, Ks) / c gives the same image, so the default frees one scale only: rho_reflect
# stays fixed and rho_transmit gives the ratio.
DEFAULT_FREE = ("l", "rb", "Kd", "Ks", "p", "rho_transmit", "D")


def default_free(target_kind: str = "render") -> tuple[str, ...]:
    """The free set a fit uses when none is given.

    ``render`` (the target is a render of this model): ``DEFAULT_FREE``. ``photo`` (a
    photograph or a strand-level render: what the model did not make): also the surface
    shadow ``rho_surface, wmin, wmax`` (Goldman's hair diffuse has no cosine; the surface
    shadow is what darkens the side away from the light), the hair albedo and the skin
    colour as RGB factors, and the wet-skin factor ``wet.Kdskin`` when ``Kdskin`` varies
    with wetness. One scale only, again: the albedo factor takes the diffuse scale, so
    ``Kd`` is free only wet (``wet.Kd``: the darkening); the skin factor takes the skin
    scale, so ``Kdskin`` is free only wet.
    """
    if target_kind == "render":
        return DEFAULT_FREE
    if target_kind == "photo":
        out = ("l", "rb", "wet.Kd", "Ks", "p", "rho_transmit", "D")
        out += ("rho_surface", "wmin", "wmax", "albedo", "skin")
        return out + (("wet.Kdskin",) if "Kdskin" in WET_FIELDS else ())
    raise ValueError(f"target kind {target_kind!r}: choose 'render' or 'photo'")


def unknowns(free, n_lights: int | None = None) -> list[str]:
    """The keys of ``free``: a field name (``Kd`` gives ``dry.Kd, wet.Kd`` for a wet-varying
    field, ``D`` for a shared one), one side of a wet-varying field (``wet.Kd``), ``albedo``
    or ``skin`` (three RGB factors each), ``light[i]`` or ``lights`` (every light's
    intensity factor; needs ``n_lights``)."""
    out = []
    fittable = [f for f in FIELDS if f not in _NOT_FITTED]
    for name in free:
        side, _, field = name.rpartition(".")
        if name in LINEAR:
            out += [f"{name}.{c}" for c in CHANNELS]
        elif name == "lights":  # without n_lights (a check before the scene is read): one
            out += [f"light[{i}]" for i in range(1 if n_lights is None else n_lights)]
        elif name.startswith("light[") and name.endswith("]") and name[6:-1].isdigit():
            i = int(name[6:-1])
            if n_lights is not None and i >= n_lights:
                raise ValueError(f"--params: {name!r}: the scene has {n_lights} light(s)")
            out.append(name)
        elif side in ("dry", "wet") and field in WET_FIELDS:
            out.append(name)
        elif not side and name in fittable:
            out += [f"dry.{name}", f"wet.{name}"] if name in WET_FIELDS else [name]
        else:
            allowed = fittable + [f"dry.X / wet.X for X in {list(WET_FIELDS)}"]
            raise ValueError(
                f"--params: {name!r} cannot be fitted; choose from {allowed}, albedo, skin, "
                "light[i] or lights"
            )
    if len(set(out)) != len(out):
        raise ValueError(f"--params: an unknown is given twice ({', '.join(free)})")
    return out


def field_of(key: str) -> str:
    return key.split(".")[-1]


def is_param(key: str) -> bool:
    return field_of(key) in FIELDS and not key.startswith(LINEAR)


def is_linear(key: str) -> bool:
    return key.startswith(tuple(f"{g}." for g in LINEAR))


def _base_value(base: WetDry, key: str) -> float:
    side = base.wet if key.startswith("wet.") else base.dry
    return float(np.asarray(getattr(side, field_of(key)), np.float64))


_INSIDE = 1e-3  # a start on a bound moves this far inside (relative to the interval): the
# slope of sigmoid/exp vanishes at a bound, and a solver could never leave it
_POSITIVE = {"l", "rb", "rt", "D", "Kd", "Ks", "p", "Kdskin"}


def _bounds_plan(keys, base: WetDry):
    """For each free parameter key in evaluation order: ``(key, lo, hi)`` where ``lo`` and
    ``hi`` are a number or the key of a value computed before (``"min:a,b"`` for a minimum)."""
    free = set(keys)

    def val(key):  # the key of a free value, or the fixed number
        return key if key in free else _base_value(base, key)

    def shared(field):
        return field  # shared fields have bare keys

    plan = []
    for side in ("dry", "wet"):
        rb, l = f"{side}.rb", f"{side}.l"
        if rb in free:
            lo = 0.0 if "rt" in free else _base_value(base, "rt")
            hi = math.inf if l in free else _base_value(base, l)
            plan.append((rb, lo, hi))
    if "rt" in free:
        plan.append(("rt", 0.0, ("min", val("dry.rb"), val("wet.rb"))))
    for side in ("dry", "wet"):
        if f"{side}.l" in free:
            plan.append((f"{side}.l", val(f"{side}.rb"), math.inf))
    if "wmax" in free:
        plan.append(("wmax", -1.0 if "wmin" in free else _base_value(base, "wmin"), 1.0))
    if "wmin" in free:
        plan.append(("wmin", -1.0, val(shared("wmax"))))
    done = {p[0] for p in plan}
    for k in keys:
        if k in done or not is_param(k):
            continue
        f = field_of(k)
        plan.append((k, 0.0, math.inf) if f in _POSITIVE else (k, 0.0, 1.0))
    return plan


def bounds_plan(keys, base: WetDry):
    """The evaluation order and bounds of every unknown of ``keys`` (see the module doc)."""
    plan = _bounds_plan([k for k in keys if is_param(k)], base)
    for k in keys:
        if k.startswith("fu["):
            plan.append((k, 0.0, 1.0))
        elif k.startswith("light[") or is_linear(k):
            plan.append((k, 0.0, math.inf))
    return plan


def _resolve(b, values, xp):
    if isinstance(b, tuple):  # ("min", a, b)
        return xp.minimum(_resolve(b[1], values, xp), _resolve(b[2], values, xp))
    if isinstance(b, str):
        return values[b]
    return b


def _strict(key: str) -> bool:
    """An unknown whose lower bound must be exceeded strictly: the length, over the base
    radius (``l > rb``)."""
    return key.endswith(".l")


# The sigmoid's argument stays in [-U_UNIT, U_UNIT] and a strict gap above its bound at
# least exp(-U_UNIT) relative: both stay distinct from their bounds in float32 (3e-7 is
# 2.5 ulp), so no iterate rounds onto a strict bound (rb = l) and fails FurParams' checks.
U_UNIT = 15.0


def natural(y: dict, plan, xp=np) -> dict:
    """Unconstrained ``y`` -> natural values (every key of ``plan``), through the bounds;
    ``xp = jax.numpy`` inside a compiled program, ``numpy`` on the host."""
    out = {}
    for key, lo, hi in plan:
        lo_v, hi_v = _resolve(lo, out, xp), _resolve(hi, out, xp)
        u = y[key]
        if isinstance(hi, (int, float)) and math.isinf(hi):
            if _strict(key):  # l = rb (1 + exp(u)): a relative gap
                out[key] = lo_v * (1 + xp.exp(xp.clip(u, -U_UNIT, 80.0)))
            else:  # a positive normal float32 above lo
                out[key] = lo_v + xp.exp(xp.clip(u, -80.0, 80.0))
        else:
            out[key] = lo_v + (hi_v - lo_v) / (1 + xp.exp(-xp.clip(u, -U_UNIT, U_UNIT)))
    return out


def unconstrained(values: dict, plan) -> dict:
    """Natural ``values`` (float64, host) -> unconstrained coordinates: the inverse of
    ``natural``. A value on (or outside) a bound moves ``_INSIDE`` of its interval inside."""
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
    """The natural start value of every key: the base parameters, the given wetness, light
    factors 1, and the linear factors ``linear_start`` (default 1)."""
    out = {}
    for k in keys:
        if k.startswith("fu["):
            out[k] = float(fus[int(k[3:-1])])
        elif k.startswith("light[") or is_linear(k):
            out[k] = 1.0 if linear_start is None else float(linear_start.get(k, 1.0))
        else:
            out[k] = _base_value(base, k)
    return out


def to_params(values: dict, base: WetDry) -> WetDry:
    """Natural values of the parameter keys on top of ``base``; values may be traced."""
    dry, wet = {}, {}
    for k, v in values.items():
        if not is_param(k):
            continue
        if k.startswith("dry."):
            dry[field_of(k)] = v
        elif k.startswith("wet."):
            wet[field_of(k)] = v
        else:
            dry[k] = wet[k] = v
    return WetDry(base.dry.replace(**dry), base.wet.replace(**wet))


def to_params_checked(values: dict, base: WetDry) -> WetDry:
    """``to_params`` on the host, validated as ``FurParams``: a ``ValueError`` names the
    field when an iterate has left what float can represent."""
    wd = to_params({k: float(v) for k, v in values.items()}, base)
    return WetDry(FurParams(**wd.dry.to_dict()), FurParams(**wd.wet.to_dict()))


def dnatural_du(y: dict, plan) -> np.ndarray:
    """``d natural / d u`` (k x k, keys in ``plan`` order) on the host by central
    differences in float64 (the ordered bounds couple the unknowns: ``l = rb + exp(u)``)."""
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
    """Unknowns that settled on a bound: ``{key: "lower" | "upper" | "runaway"}``. On a
    bound: within ``1e-3`` of the interval (relative), where the slope of the sigmoid or the
    exponential has all but vanished; ``runaway``: an unbounded unknown above 1000x its
    start's distance from its lower bound (``p`` -> 2e5, ``Ks`` -> 1e3)."""
    nat = natural({k: np.float64(v) for k, v in y.items()}, plan)
    out = {}
    for key, lo, hi in plan:
        lo_v, hi_v = float(_resolve(lo, nat, np)), float(_resolve(hi, nat, np))
        v = float(nat[key])
        if math.isinf(hi_v):
            d0 = max(abs(start[key] - lo_v), 1e-12)
            if v - lo_v <= 1e-3 * d0:
                out[key] = "lower"
            elif v - lo_v >= 1e3 * d0:
                out[key] = "runaway"
        else:
            t = (v - lo_v) / (hi_v - lo_v)
            if t <= 1e-3:
                out[key] = "lower"
            elif t >= 1 - 1e-3:
                out[key] = "upper"
    return out
