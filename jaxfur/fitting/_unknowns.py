"""The unknowns of a fit and their bounds.

The unknowns are a chosen subset of ``FurParams`` fields, tied between the dry and wet sets
where the SPEC shares them (only ``l, rb, Kd, Ks, p`` get a dry and a wet value), keyed
``dry.Kd`` / ``wet.Kd`` / ``D``. Bounds come from reparametrisation, so no iterate can leave
the model: positive fields are ``exp(u)``, factors in [0, 1] are ``sigmoid(u)``, cosines
are ``tanh(u)``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..model._params import FIELDS, WET_FIELDS, FurParams, WetDry

DEFAULT_FREE = ("l", "rb", "Kd", "Ks", "p", "rho_reflect", "rho_transmit", "D")
_POSITIVE = {"l", "rb", "rt", "D", "Kd", "Ks", "p", "Kdskin"}
_UNIT = {"rho_reflect", "rho_transmit", "rho_surface", "s"}
_COSINE = {"wmin", "wmax"}


def _is_unit(name):
    return name in _UNIT or name.startswith("fu[")


_INSIDE = 1e-3  # a start on a bound of [0, 1] or [-1, 1] moves this far inside: the slope
# of sigmoid/tanh vanishes at the bound, and a solver could never leave it


def to_u(name, v):
    """Natural value -> unconstrained coordinate, on the host (float64 NumPy)."""
    v = np.float64(v)
    if name in _POSITIVE:
        return np.log(v)
    if _is_unit(name):
        v = np.clip(v, _INSIDE, 1 - _INSIDE)
        return np.log(v) - np.log1p(-v)
    return np.arctanh(np.clip(v, -1 + _INSIDE, 1 - _INSIDE))


def from_u(name, u, xp=jnp):
    """Unconstrained coordinate -> natural value: ``xp = jnp`` inside the residual,
    ``np`` on the host (no XLA dispatch for a handful of scalars)."""
    if name in _POSITIVE:
        return xp.exp(xp.clip(u, -80, 80))  # stays a positive normal float even in float32
    if _is_unit(name):
        return 1 / (1 + xp.exp(-u))
    return xp.tanh(u)


def dtheta_du(name, theta):
    if name in _POSITIVE:
        return theta
    if _is_unit(name):
        return theta * (1 - theta)
    return 1 - theta**2


def unknowns(free) -> list[str]:
    """The names of the unknowns: ``dry.Kd``, ``wet.Kd`` for wet-varying fields, else ``D``."""
    out = []
    for name in free:
        if name not in FIELDS or name == "ni":
            raise ValueError(
                f"--params: {name!r} cannot be fitted; choose from "
                f"{[f for f in FIELDS if f != 'ni']}"
            )
        out += [f"dry.{name}", f"wet.{name}"] if name in WET_FIELDS else [name]
    return out


def field_of(key):
    return key.split(".")[-1]


def pack(wd: WetDry, keys) -> dict:
    y = {}
    for k in keys:
        side = wd.wet if k.startswith("wet.") else wd.dry
        y[k] = jnp.asarray(
            to_u(field_of(k), np.asarray(getattr(side, field_of(k)))), jnp.result_type(float)
        )
    return y


def unpack(y: dict, base: WetDry, xp=jnp) -> WetDry:
    dry_changes, wet_changes = {}, {}
    for k, u in y.items():
        if k.startswith("fu["):
            continue
        v = from_u(field_of(k), u if xp is jnp else np.float64(u), xp)
        if k.startswith("dry."):
            dry_changes[field_of(k)] = v
        elif k.startswith("wet."):
            wet_changes[field_of(k)] = v
        else:  # shared
            dry_changes[k] = wet_changes[k] = v
    return WetDry(base.dry.replace(**dry_changes), base.wet.replace(**wet_changes))


def unpack_checked(y: dict, base: WetDry) -> WetDry:
    """``unpack`` on the host (NumPy) and validated as ``FurParams``: a ``ValueError`` names
    the field when an iterate has left what float can represent."""
    wd = unpack({k: np.asarray(v) for k, v in y.items()}, base, np)
    return WetDry(FurParams(**wd.dry.to_dict()), FurParams(**wd.wet.to_dict()))
