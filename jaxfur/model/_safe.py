"""Guarded primitives: every sqrt, division, power and normalisation of the model.

Each function returns finite values *and* finite gradients on its whole domain, using the
double-``where`` pattern: the unsafe operand is replaced by a harmless value *before* the
operation, and the result is selected *after* it, so that no NaN or Inf can flow back
through the branch that was not taken.

Vectors are planar: a ``Vec3`` is a tuple of three arrays (x, y, z) of any common
broadcast shape, so that every dot and cross product is written out per component and XLA
vectorises across pixels (see PERFORMANCE-NOTES.md: 2-3x faster than ``(h, w, 3)``).

Thresholds are derived from the dtype, so the same code serves float64 references,
float32 and the 16-bit formats.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

Vec3 = tuple[ArrayLike, ArrayLike, ArrayLike]


def eps(x) -> float:
    """Machine epsilon of ``x``'s (floating) dtype."""
    return float(jnp.finfo(jnp.result_type(x)).eps)


def tiny(x) -> float:
    """Smallest positive normal number of ``x``'s dtype."""
    return float(jnp.finfo(jnp.result_type(x)).tiny)


def dot(a: Vec3, b: Vec3) -> Array:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def safe_sqrt(x: Array, *, floor: float | None = None) -> Array:
    """``sqrt(x)`` for ``x > floor``, else 0; gradient 0 (not Inf) below the floor.

    The default floor is ``sqrt(tiny)`` (1e-19 in float32), so ``d sqrt / dx`` stays below
    ``1 / (2 tiny^(1/4))`` (1.5e9 in float32) while sines down to ~3e-10 are still resolved:
    ``sin(L, T) / L.N`` stays accurate when both vanish together (light grazing along the
    hair).
    """
    floor = tiny(x) ** 0.5 if floor is None else floor
    ok = x > floor
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1)), 0)


def norm(v: Vec3) -> Array:
    return safe_sqrt(dot(v, v))


def sin_between(a: Vec3, b: Vec3) -> tuple[Array, Vec3]:
    """``sin(A, B) = |A x B|`` (SPEC intro), accurate near parallel; also returns ``A x B``."""
    c = cross(a, b)
    return norm(c), c


def normalize(v: Vec3, fallback: Vec3, min_length: float | None = None) -> Vec3:
    """``v / |v|``, or ``fallback`` where ``|v| <= min_length`` (default ``eps``)."""
    n2 = dot(v, v)
    floor = eps(n2) ** 2 if min_length is None else min_length**2
    ok = n2 > floor
    inv = jnp.where(ok, 1 / jnp.sqrt(jnp.where(ok, n2, 1)), 0)
    return tuple(jnp.where(ok, vi * inv, fi) for vi, fi in zip(v, fallback))


def safe_div(num: Array, den: Array, ok: Array, fallback) -> Array:
    """``num / den`` where ``ok``, else ``fallback``; ``den`` is never used where not ``ok``."""
    return jnp.where(ok, num / jnp.where(ok, den, 1), fallback)


def safe_pow(base: Array, one_minus_base: Array, p: Array) -> Array:
    """``max(base, 0) ** p`` for ``p > 0``, given ``1 - base`` computed without cancellation.

    ``exp(p log(base))``, with ``log(base) = log1p(-(1 - base))`` for ``base >= 1/2``: near
    1 the relative error of the result is then ``p`` times that of ``1 - base``, not ``p``
    times that of ``base`` (with ``p = 1e4``, 1e-6 instead of 6e-4 in float32). Exactly 0
    (gradient 0) where ``base <= sqrt(tiny)``, which bounds ``d/dbase`` and keeps ``d/dp``
    finite.
    """
    ok = base > tiny(base) ** 0.5
    near_one = base >= 0.5
    log_small = jnp.log(jnp.where(ok & ~near_one, base, 1))
    log_near_one = jnp.log1p(-jnp.where(near_one, one_minus_base, 0))
    return jnp.where(ok, jnp.exp(p * jnp.where(near_one, log_near_one, log_small)), 0)


def smoothstep37(x: Array, a: Array, b: Array) -> Array:
    """Cubic ``3t^2 - 2t^3`` of ``t = (x - a) / (b - a)`` clamped to [0, 1] (3.7).

    Named after (3.7): GLSL reserves ``smoothstep``, whose argument order differs. The
    argument order is the thesis' ``smoothstep(x, a, b)``, not GLSL's
    ``smoothstep(edge0, edge1, x)``. ``a == b`` is a step: 1 where ``x > a``.
    """
    width = b - a
    ok = width > eps(x) ** 2
    t = jnp.clip(safe_div(x - a, width, ok, 0), 0, 1)
    t = jnp.where(ok, t, (x > a).astype(t.dtype))
    return t * t * (3 - 2 * t)
