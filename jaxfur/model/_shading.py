"""The per-pixel Dry and Wet Fake Fur model: skin, shadows and the blend (3.16-3.19)."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._adjoint import radiance_hand
from ._features import Features
from ._gbuffer import GBuffer, Light, check_visibility
from ._hair import (
    psi_diffuse,
    psi_hair,
)
from ._native import concrete, out_of_scope, radiance_native, shade_now
from ._one_pass import light_factors, radiance_one_pass, view_terms
from ._opacity import A_h, alpha_f
from ._params import FurParams, WetDry, check_fu
from ._tangents import hair_frame
from ._wetness import local_params

# Up to this many lights the light loop is unrolled (one fused kernel); beyond, lax.scan.
_UNROLL_LIGHTS = 16


def shade(
    gbuffer: GBuffer,
    params: FurParams | WetDry,
    lights: Sequence[Light],
    *,
    fu=None,
    drying: bool = False,
    features: Features | None = None,
    adjoint: str = "jax",
    kernel: str = "jax",
) -> Float[Array, "3 h w"]:
    """Linear RGB radiance ``lambda`` of (3.19), summed over ``lights``, shape ``(3, h, w)``.

    ``params`` is a ``FurParams``, or a ``WetDry`` with the global wetness ``fu`` in [0, 1]
    (3.20); then the G-buffer's wetness map (or, with ``drying=True``, its drying map or
    the inverted wetness map) gives each pixel its local wetness (SPEC 5.2).
    The computation runs in the G-buffer's dtype. ``features`` overrides the automatic
    choice of terms (``Features.of``); ``Features.of(...).general()`` is the general path.
    ``adjoint="hand"`` gives reverse mode (``jax.grad``) in the parameters the
    hand-derived adjoint of ``_adjoint.py`` (one recompute-and-reduce pass; no forward
    mode); the default ``"jax"`` is JAX's own differentiation of the equations.
    ``kernel="native"`` computes the value with the optional C kernel (``_native.py``;
    ``native_available()``) where the inputs are in its scope (float32, 0-d parameter
    fields, CPU arrays, ``adjoint="jax"``), else with the JAX kernel; its derivatives are
    the JAX kernel's.

    Arguments
    ---------
    gbuffer
        The ``GBuffer`` (its dtype is the computation's).
    params
        ``FurParams``, or ``WetDry`` (then ``fu`` is required).
    lights
        A sequence of ``Light`` (zero lights give black).
    fu
        The global wetness in [0, 1], for a ``WetDry``; traced values are fine.
    drying
        Drive the drying map instead of the wetness map (SPEC 5.2).
    features
        Which terms to evaluate (default: ``Features.of`` the inputs).
    adjoint
        ``"jax"`` (default) or ``"hand"``.
    kernel
        ``"jax"`` (default) or ``"native"`` (falls back to ``"jax"`` outside its scope).

    Returns
    -------
    ``(3, h, w)`` array
        Linear RGB radiance; 0 outside ``gbuffer.mask`` (if any). Differentiable in every
        parameter field, ``fu`` and the G-buffer planes.
    """
    if adjoint not in ("jax", "hand"):
        raise ValueError(f"shade: adjoint = {adjoint!r}; allowed: 'jax' or 'hand'")
    if kernel not in ("jax", "native"):
        raise ValueError(f"shade: kernel = {kernel!r}; allowed: 'jax' or 'native'")
    if not isinstance(gbuffer, GBuffer):
        raise ValueError(f"shade: gbuffer must be a GBuffer, got {type(gbuffer).__name__}")
    if isinstance(params, WetDry):
        if fu is None:
            raise ValueError("shade: params is a WetDry; pass the global wetness fu in [0, 1]")
        fu = check_fu(fu)
        if fu.ndim != 0:
            raise ValueError(
                f"shade: fu must be a scalar, got shape {tuple(fu.shape)} "
                "(use a wetness map for per-pixel wetness)"
            )
    elif isinstance(params, FurParams):
        if fu is not None:
            raise ValueError("shade: fu applies to a WetDry; a FurParams is already at one wetness")
        fu = jnp.zeros(())
    else:
        raise ValueError(
            f"shade: params must be a FurParams or a WetDry, got {type(params).__name__}"
        )
    lights = tuple(lights)
    for i, light in enumerate(lights):
        if not isinstance(light, Light):
            raise ValueError(f"shade: lights[{i}] must be a Light, got {type(light).__name__}")
    check_visibility(gbuffer, len(lights), "shade")
    if features is None:
        features = Features.of(gbuffer, params, len(lights), drying)
    elif features.n_lights != len(lights):
        raise ValueError(
            f"shade: features.n_lights = {features.n_lights} but {len(lights)} lights were given"
        )
    if kernel == "native" and out_of_scope(gbuffer, params, adjoint) is not None:
        kernel = "jax"  # outside the native kernel's scope (_native.py): the same result
    if kernel == "native" and concrete(gbuffer, params, fu, lights):  # no trace: no callback
        return shade_now(features, gbuffer, params, lights, fu)
    dt = gbuffer.dtype
    if lights:
        dirs = jnp.stack([jnp.asarray(light.direction, dt) for light in lights])
        colors = jnp.stack([jnp.asarray(light.color, dt) for light in lights])
    else:
        dirs = colors = jnp.zeros((0, 3), dt)
    fu = jnp.asarray(fu, dt)
    return _shade(gbuffer, params.astype(dt), dirs, colors, fu, features, adjoint, kernel)


@eqx.filter_jit
def _shade(gb: GBuffer, params, dirs, colors, fu, f: Features, adjoint="jax", kernel="jax"):
    if kernel == "native":  # masked by the kernel itself
        return radiance_native(f, gb, params, dirs, colors, fu)
    # the bool mask stays outside the custom_jvp (it has no tangent)
    unmasked = (
        gb
        if gb.mask is None
        else eqx.tree_at(lambda g: g.mask, gb, None, is_leaf=lambda x: x is None)
    )
    radiance = radiance_hand if adjoint == "hand" else _radiance
    out = radiance(f, unmasked, params, dirs, colors, fu)
    return jnp.where(gb.mask, out, 0) if f.mask else out


# Two layouts of the same equations, chosen by what XLA's CPU backend compiles best:
#
# - value: the per-pixel tree evaluated once into three planes a light, then the colour
#   channels (_one_pass.radiance_one_pass; an optimisation barrier between the stages keeps
#   XLA from fusing the tree into each channel again). Beyond _UNROLL_LIGHTS lights, the
#   channel-first layout: every intermediate has the output's shape (3, h, w), the G-buffer
#   planes broadcast over the colour channel before any arithmetic, one fused kernel that
#   evaluates the tree once per channel (XLA's cost analysis: 3 x 18 transcendentals a
#   pixel for 2 lights, against 18 for the one-pass form). A stack of the planes or a
#   multi-output kernel is much worse (up to 1 s).
# - derivatives (JVP, and reverse mode through its transpose): per-pixel (h, w)
#   intermediates, broadcast over channels only at the end; the channel-first layout
#   would triple every tangent and residual (reverse mode 400 ms vs 220 ms, one JVP
#   180 ms vs 95 ms).
# The custom_jvp below gives each its layout; tests check that both agree.


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _radiance(f: Features, gb: GBuffer, params, dirs, colors, fu):
    if f.n_lights <= _UNROLL_LIGHTS:  # the per-pixel tree once, then the channels (_one_pass)
        return radiance_one_pass(f, gb, params, dirs, colors, fu)
    return _radiance_impl(f, gb, params, dirs, colors, fu, channels_first=True)


@_radiance.defjvp
def _radiance_jvp(f, primals, tangents):
    return jax.jvp(lambda *a: _radiance_impl(f, *a, channels_first=False), primals, tangents)


def _radiance_impl(f: Features, gb: GBuffer, params, dirs, colors, fu, channels_first: bool):
    """lambda of (3.19) summed over the lights, before the mask."""
    dt = gb.dtype
    h, w = gb.shape

    def per_channel(x):
        if x is None or not channels_first:
            return x
        return jnp.broadcast_to(x[:, None], (x.shape[0], 3, h, w))

    N, T, E = hair_frame(
        per_channel(gb.normal),
        per_channel(gb.tangent),
        per_channel(gb.view),
        per_channel(gb.tangent_map) if f.tangent_map else None,
    )
    maps = [
        m if m is None or not channels_first else jnp.broadcast_to(m, (3, h, w))
        for m in (gb.wetness, gb.drying)
    ]
    P, _ = local_params(f, params, fu, *maps)  # (3.20), SPEC 5.2; fu validated in shade()
    vt = view_terms(f, P, N, T, E)  # the view's sines and cosines, the lobe's tangent
    sin_TE, EN = vt[0], vt[-1]
    DA = P.D * A_h(P.l, P.rb, P.rt)
    aE = alpha_f(sin_TE, EN, DA, P.ni, finite_ni=f.finite_ni)  # alpha_f(E), (3.15)
    # (3.19): the light colour, albedo and skin carry the channel axis
    alb = gb.albedo
    skin3 = (gb.skin if f.skin else alb) * P.Kdskin  # psi_skin (3.16)

    def light_terms(L):
        """The bracket of (3.19) for one light of unit intensity, ``(3, h, w)``."""
        sin_TL, aL, fd, fs, spec, w_hair, spec2 = light_factors(f, P, N, T, vt, DA, aE, L)
        tint = P.tint if f.tint else None  # R29
        hair = psi_hair(fd, fs, psi_diffuse(P.Kd, sin_TL), alb, spec, tint)  # (3.8)
        w_skin = (1 - aE) * (1 - aL)  # [1 - alpha_f(E)] [1 - alpha_f(L)], (3.17)
        if f.second_lobe:  # the second, white lobe outside f_dir (R32)
            hair = hair + fs * spec2
        return w_hair * hair + w_skin * skin3

    out = jnp.zeros((3, *gb.shape), dt)

    def add(out, terms, I):
        return out + I[:, None, None] * terms

    # the cast shadow of light i (GBuffer.visibility, docs/model.md) scales its whole term
    vis = per_channel(gb.visibility) if f.cast_shadow else None
    if f.n_lights <= _UNROLL_LIGHTS:
        for i in range(f.n_lights):
            term = light_terms(dirs[i])
            out = add(out, term if vis is None else vis[i] * term, colors[i])
    else:

        def body(out, x):
            L, I, V = x
            return add(out, light_terms(L) if V is None else V * light_terms(L), I), None

        out, _ = jax.lax.scan(body, out, (dirs, colors, vis))
    return out
