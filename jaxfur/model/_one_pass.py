"""Forward shading at one evaluation of the per-pixel tree (issue 10, item 3).

(3.19) is, per light ``i`` and colour channel ``c``,

    I_ic [w_hair f_dir f_surface (psi_diffuse albedo_c + psi_specular) + w_skin psi_skin_c],

so everything but the light colour, the albedo and the skin colour is one per-pixel scalar
tree. ``pixel_weights`` evaluates it once per pixel into planes a light
(``a = w_hair f_dir f_surface psi_diffuse``, ``b = w_hair f_dir f_surface psi_specular``,
``c = w_skin``; with a specular tint, R29, ``a + tint b`` and ``(1 - tint) b``; the second,
white lobe, R32, joins ``b`` as ``w_hair f_surface psi_specular2``);
``channel_tail`` forms ``sum_i I_ic (a_i albedo_c + b_i + c_i skin_c)``.
Without a separate skin colour ``skin_c = Kdskin albedo_c`` (3.16), so two planes a light
suffice: ``d = a + Kdskin c`` and ``b``, and the tail is ``sum_i I_ic (d_i albedo_c + b_i)``.

Between the two stages sits ``jax.lax.optimization_barrier``: XLA's CPU backend does not
fuse multi-output loops, so without it each consumer of a plane would re-evaluate the
tree (once per channel, as the channel-first kernel does); the barrier makes the planes
real arrays, computed once. It is an identity to JAX's transformations (jit, vmap, grad
see through it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._features import Features
from ._gbuffer import GBuffer
from ._hair import (
    K_dihedral,
    f_dir,
    f_surface,
    facet_cosine,
    half_angle_power,
    psi_diffuse,
    psi_specular,
    specular_base,
    terminator_cosine,
)
from ._opacity import A_h, alpha_f
from ._safe import dot, normalize, sin_between
from ._tangents import hair_frame, specular_tangent
from ._wetness import local_params


def view_terms(f: Features, P, N, T, E):
    """What every light reads of the view: ``(sin_TE, T x E)``, then the specular lobe's
    tangent ``T_s`` (R30; ``T`` without a shift) with its ``sin(T_s, E)`` and ``T_s.E``,
    then ``T.E`` (the second lobe's, R32), ``E`` (its facet's, R34) and ``E.N`` (alpha_f(E)'s
    and the view terminator's, R36)."""
    sin_TE, cTE = sin_between(T, E)
    cos_TE, EN = dot(T, E), dot(E, N)
    if not (f.specular and f.shift):
        return sin_TE, cTE, T, sin_TE, cos_TE, cos_TE, E, EN
    Ts = specular_tangent(T, N, P.shift)
    return sin_TE, cTE, Ts, sin_between(Ts, E)[0], dot(Ts, E), cos_TE, E, EN


def light_factors(f: Features, P, N, T, view_terms, DA, aE, L):
    """What one light contributes per pixel, for the direction ``L`` toward it (any
    length: normalised here): ``(sin_TL, alpha_f(L), f_dir, f_surface, psi_specular,
    w_hair, psi_specular2)``: the first lobe with its back-scattering factor (R35), the last
    the second, white lobe's (R32: of the unshifted tangent, outside ``f_dir``; with its
    facet factor, R34). ``view_terms`` is
    ``view_terms(...)``'s; terms ``f`` leaves out are their neutral values. Shared by this
    module's planes and ``_shading``'s per-channel kernel."""
    sin_TE, cTE, Ts, sin_TsE, cos_TsE, cos_TE, E, EN = view_terms
    L = normalize((L[0], L[1], L[2]), (0.0, 0.0, 1.0))
    sin_TL, cTL = sin_between(T, L)
    NL = dot(N, L)
    aL = alpha_f(sin_TL, NL, DA, P.ni, finite_ni=f.finite_ni)  # alpha_f(L_i)
    # K drops out of (3.5) when rho_reflect == rho_transmit (but not out of R35's factor)
    lobe_k = f.specular and f.lobe_k
    K = K_dihedral(cTL, cTE, sin_TL, sin_TE) if f.directional or lobe_k else None
    fd = f_dir(K, P.rho_reflect, P.rho_transmit) if f.directional else P.rho_reflect
    if f.surface_shadow:  # (3.6, 3.7), at the cosine shifted with the view (R36)
        x = terminator_cosine(NL, EN, P.wview) if f.view_terminator else NL
        fs = f_surface(x, P.rho_surface, P.wmin, P.wmax)
    else:
        fs = 1.0
    if f.specular:  # the lobe sees T_s (R30; T itself without a shift: view_terms)
        sin_TsL = sin_between(Ts, L)[0] if f.shift else sin_TL
        base = specular_base(dot(Ts, L), cos_TsE, sin_TsL, sin_TsE, convention=f.convention)
        spec = psi_specular(P.Ks, P.p, *base)
        if lobe_k:  # R35: gathered toward back-scattering
            spec = spec * half_angle_power(K, P.qK)
    else:
        spec = 0.0
    if f.second_lobe:  # R32: the unshifted tangent's lobe, white
        base2 = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, convention=f.convention)
        spec2 = psi_specular(P.Ks2, P.p2, *base2)
        if f.facet:  # R34: weighted by how far its facet faces out of the coat
            spec2 = spec2 * half_angle_power(facet_cosine(L, E, T, N), P.q2)
    else:
        spec2 = 0.0
    w_hair = aE * (1 - P.s * aL) if f.hair_shadow else aE  # alpha_f(E) [1 - s alpha_f(L)]
    return sin_TL, aL, fd, fs, spec, w_hair, spec2


def pixel_weights(f: Features, gb: GBuffer, params, dirs, fu):
    """The per-pixel planes of (3.19): per light a tuple of ``(h, w)`` planes, ``(a, b, c)``
    with a skin colour, else ``(d, b)`` (see module docstring), and the interpolated
    parameters (3.20)."""
    N, T, E = hair_frame(gb.normal, gb.tangent, gb.view, gb.tangent_map if f.tangent_map else None)
    P, _ = local_params(f, params, fu, gb.wetness, gb.drying)
    vt = view_terms(f, P, N, T, E)
    sin_TE, EN = vt[0], vt[-1]
    DA = P.D * A_h(P.l, P.rb, P.rt)
    aE = alpha_f(sin_TE, EN, DA, P.ni, finite_ni=f.finite_ni)  # alpha_f(E), (3.15)
    planes = []
    for i in range(f.n_lights):
        sin_TL, aL, fd, fs, spec, w_hair, spec2 = light_factors(
            f, P, N, T, vt, DA, aE, (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        )
        g = w_hair * (fd * fs)  # (3.8) without the albedo
        a, b, c = g * psi_diffuse(P.Kd, sin_TL), g * spec, (1 - aE) * (1 - aL)  # c: (3.17)
        if f.tint:  # the lobe's coloured share joins the albedo's plane (R29)
            a, b = a + P.tint * b, (1 - P.tint) * b
        if f.second_lobe:  # the second lobe is white, outside f_dir (R32)
            b = b + w_hair * fs * spec2
        # without a skin colour psi_skin = Kdskin albedo (3.16): a + Kdskin c is one plane
        ws = (a, b, c) if f.skin else (a + P.Kdskin * c, b)
        if f.cast_shadow:  # light i's cast shadow scales its whole term (docs/model.md)
            ws = tuple(gb.visibility[i] * x for x in ws)
        planes.append(tuple(jnp.broadcast_to(x, sin_TE.shape) for x in ws))
    return tuple(planes), P


def channel_tail(f: Features, gb: GBuffer, P, weights, colors):
    """``sum_i I_ic (a_i albedo_c + b_i + c_i psi_skin_c)``, ``(3, h, w)`` (3.16, 3.19)."""
    alb = gb.albedo
    out = jnp.zeros((3, *gb.shape), gb.dtype)
    for i in range(f.n_lights):
        if f.skin:
            a, b, c = weights[i]
            term = a * alb + b + c * (gb.skin * P.Kdskin)  # psi_skin (3.16)
        else:
            d, b = weights[i]
            term = d * alb + b
        out = out + colors[i][:, None, None] * term
    return out


def radiance_one_pass(f: Features, gb: GBuffer, params, dirs, colors, fu):
    """lambda of (3.19) summed over the lights, before the mask: the per-pixel planes once,
    behind an optimisation barrier, then the per-channel tail."""
    weights, P = pixel_weights(f, gb, params, dirs, fu)
    weights = jax.lax.optimization_barrier(weights)
    return channel_tail(f, gb, P, weights, colors)
