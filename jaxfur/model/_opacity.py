"""Opacity of the fur layer (thesis 3.1.2, equations 3.9-3.15)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jaxtyping import Float

from ._params import FurParams
from ._safe import dot, safe_div, sin_between, tiny
from ._tangents import hair_frame

# Total coverage c = D A_h g beyond which alpha_f rounds to 1 even in float64
# (1 - exp(-40) = 1 - 4e-18). Saturating there keeps d c / d(V.N) bounded.
C_SATURATE = 40.0


def A_h(l: Array, rb: Array, rt: Array) -> Array:
    """Projected area of one hair, a truncated cone seen side on (3.9).

    Arguments:
        l: hair length (mm).
        rb, rt: base and tip radius (mm).

    Returns:
        ``l (rb + rt) / 2`` (mm²).
    """
    return l * (rb + rt) / 2  # (3.9)


def alpha_f(sin_VT: Array, VN: Array, DA: Array, ni: Array, *, finite_ni: bool = True) -> Array:
    """``1 - (1 - alpha_h)^ni`` with ``alpha_h = D A_h g / ni``, ``g = sin(V,T) / V.N``.

    Equations 3.13-3.15, evaluated as SPEC 2 says: ``-expm1(ni log1p(-alpha_h))``, exact
    in float32 for tiny ``alpha_h`` (the naive power is 0 below 6e-8) and for large
    ``ni``. Where ``ni = inf`` the Poisson limit ``1 - exp(-D A_h g)`` is used (double
    ``where``: the ``inf * 0`` of the binomial form is never evaluated).
    ``finite_ni=False`` is the static specialisation for ``ni = inf`` everywhere.

    Saturated pixels give exactly 1: ``V.N <= sqrt(tiny)`` (grazing or below the surface;
    the SPEC's ``V.N <= 0``, extended by the smallest margin that keeps ``1 / V.N^2``
    finite), ``alpha_h >= 1`` (the clamp of 3.13), or ``D A_h g >= 40`` (where
    ``alpha_f`` rounds to 1 even in float64), which keeps ``d alpha / d(V.N)`` bounded.
    docs/model.md R7-R9.

    Arguments:
        sin_VT: ``|V x T|``.
        VN: ``V.N``.
        DA: ``D A_h``, density times hair area.
        ni: hairs in the reference region (``inf``: the Poisson limit).
        finite_ni: static; False when ``ni = inf`` everywhere.

    Returns:
        ``alpha_f(V)`` in [0, 1].
    """
    num = DA * sin_VT
    vn_ok = VN > tiny(VN) ** 0.5
    limit = jnp.minimum(ni, C_SATURATE) if finite_ni else C_SATURATE
    ok = vn_ok & (num < limit * jnp.where(vn_ok, VN, 0))
    c = safe_div(num, VN, ok, 0)  # D A_h g                                  (3.13, 3.14)
    if finite_ni:
        fin = jnp.isfinite(ni)
        ni_f = jnp.where(fin, ni, 1)
        a = jnp.minimum(c * (1 / ni_f), 1 - jnp.finfo(c.dtype).eps)  # alpha_h (< 1 where ok)
        c = jnp.where(fin, -ni_f * jnp.log1p(-a), c)  # -ni log1p(-alpha_h)
    return jnp.where(ok, -jnp.expm1(-c), 1)  # (3.15)


def opacity(
    V: Float[Array, "3 h w"], T: Float[Array, "3 h w"], N: Float[Array, "3 h w"], params: FurParams
) -> Float[Array, "h w"]:
    """``alpha_f(V)`` of (3.15) for view or light directions ``V`` (vectors normalised here).

    Arguments:
        V: ``(3, h, w)`` directions to the eye or to a light.
        T: ``(3, h, w)`` hair tangents.
        N: ``(3, h, w)`` surface normals.
        params: a ``FurParams`` (a fixed wetness: use ``WetDry.at(fu)``).

    Returns:
        ``(h, w)`` fur opacity in the direction ``V``.
    """
    if not isinstance(params, FurParams):
        raise ValueError(f"opacity: params must be a FurParams, got {type(params).__name__}")
    dt = V.dtype
    p = params.astype(dt)
    Nu, Tu, Vu = hair_frame(N, T, V)
    sin_VT, _ = sin_between(Vu, Tu)
    return alpha_f(sin_VT, dot(Vu, Nu), p.D * A_h(p.l, p.rb, p.rt), p.ni)
