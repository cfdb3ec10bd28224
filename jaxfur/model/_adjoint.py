"""A hand-derived adjoint of (3.19) for the fur parameters (issue 10, item 4).

``radiance_hand`` computes the same image as ``radiance_one_pass``; its reverse-mode
derivative (a ``jax.custom_vjp``) is one recompute-and-reduce pass: the backward
re-evaluates the per-pixel tree from the inputs (nothing but the inputs is stored) and
applies the partial derivatives of the equations written out below, then sums each
parameter's per-pixel gradient over the pixels it broadcast to (a scalar field: all of
them, every such sum in one loop; a per-pixel map: none). Inside one compiled
``value_and_grad`` XLA may share the recomputed planes with the forward's (it did: common
subexpressions of the two passes are computed once).

With ``g_i = w_hair_i f_dir_i f_surface_i`` (3.8, 3.18), ``c_i = w_skin_i`` (3.17) and the
light colour ``I_i`` (times the cast-shadow visibility ``V_i`` where the G-buffer has
one), (3.19) is, per channel ``k``,

    out_k = sum_i I_ik [ g_i Kd sin(T,L_i) albedo_k + g_i Ks lobe_i t_k + c_i Kdskin S_k ],

``lobe_i`` times ``((1 + K_i)/2)^qK`` with the back-scattering factor of R35; plus, with
the second, white lobe (R32), ``I_ik w_i f_surface_i Ks2 lobe2_i`` (``lobe2_i``
of the untilted tangent, outside ``f_dir``; with the facet factor of R34, times
``((1 + c_i)/2)^q2``),

``f_surface_i`` of ``N.L_i + wview (1 - clamp(N.E, 0, 1))`` with R36's view terminator
(whose derivative in ``wview`` is the smoothstep's in its argument, ``-(d/dwmin +
d/dwmax)``, times ``1 - clamp(N.E, 0, 1)``),

``S`` the skin colour (the albedo without one, 3.16), ``lobe_i = max(0, base_i)^p``
(3.2) and ``t_k = (1 - tint) + tint albedo_k`` the lobe's colour (R29). With the output
cotangent ``u`` (``(3, h, w)``), the three per-pixel sums ``gd_i = sum_k u_k I_ik albedo_k``,
``gb_i = sum_k u_k I_ik`` and ``gs_i = sum_k u_k I_ik S_k`` carry everything the backward
needs of the colour axis.

One partial derivative is not written out: the lobe's in ``shift`` (R30), where ``T_s``
normalises ``T + shift N``; it is a forward-mode JVP of the lobe alone, per pixel.

What it does not derive by hand: the cotangents of the G-buffer and of the lights (the
geometry). When those are asked for (a perturbed G-buffer, light or colour input), the
backward adds JAX's own reverse mode of ``radiance_one_pass`` for them. A ``custom_vjp``
has no forward mode: ``jax.jvp`` of ``shade(..., adjoint="hand")`` is an error; the default
path (``adjoint="jax"``) serves forward mode. The lights are unrolled at any count (the
default path scans beyond 16), so the program grows with them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

from ._features import Features
from ._gbuffer import GBuffer
from ._hair import K_dihedral, facet_cosine, specular_base, terminator_cosine
from ._one_pass import radiance_one_pass
from ._opacity import C_SATURATE, A_h
from ._params import FIELDS, WET_FIELDS, FurParams, WetDry
from ._safe import dot, eps, normalize, safe_div, sin_between, tiny
from ._tangents import hair_frame, specular_tangent
from ._wetness import local_params


def _min_weight(x, bound):
    """d min(x, bound) / dx as JAX's ``minimum`` defines it (1/2 at a tie)."""
    return jnp.where(x < bound, 1.0, jnp.where(x == bound, 0.5, 0.0)).astype(x.dtype)


def alpha_f_partials(sin_VT, VN, DA, ni, *, finite_ni: bool):
    """``alpha_f`` of (3.15) (the same operations as ``_opacity.alpha_f``) and its partial
    derivatives in ``DA = D A_h`` and ``ni``.

    With ``c0 = DA g``, ``g = sin(V,T)/V.N`` (3.13, 3.14), ``a = c0/ni`` (alpha_h, clamped
    below 1), ``c = -ni log1p(-a)`` and ``alpha = 1 - exp(-c)``:
    ``d alpha/dc = exp(-c)``, ``dc/dc0 = 1/(1 - a)``, ``dc/dni = -log1p(-a) - a/(1 - a)``
    (``-log1p(-a)`` where the clamp holds: ``a`` then does not move); the Poisson limit
    ``ni = inf``: ``c = c0``, ``dc/dni = 0``. Saturated pixels (R8, R9): 0.

    Returns:
        ``(alpha, d alpha / d DA, d alpha / d ni)``.
    """
    num = DA * sin_VT
    vn_ok = VN > tiny(VN) ** 0.5
    limit = jnp.minimum(ni, C_SATURATE) if finite_ni else C_SATURATE
    ok = vn_ok & (num < limit * jnp.where(vn_ok, VN, 0))
    c = safe_div(num, VN, ok, 0)  # D A_h g                                  (3.13, 3.14)
    g = safe_div(sin_VT, VN, ok, 0)  # g (3.14): d c0 / d DA
    if finite_ni:
        fin = jnp.isfinite(ni)
        ni_f = jnp.where(fin, ni, 1)
        r = c * (1 / ni_f)
        top = 1 - jnp.finfo(c.dtype).eps
        a = jnp.minimum(r, top)  # alpha_h (3.13)
        free = _min_weight(r, top)  # d a / d r
        log1m = jnp.log1p(-a)
        inv = 1 / (1 - a)  # a <= 1 - eps: finite
        dc_dc0 = jnp.where(fin, free * inv, 1)
        dc_dni = jnp.where(fin, -log1m - free * a * inv, 0)
        c = jnp.where(fin, -ni_f * log1m, c)  # -ni log1p(-alpha_h)
    else:
        dc_dc0, dc_dni = 1.0, 0.0
    alpha = jnp.where(ok, -jnp.expm1(-c), 1)  # (3.15)
    da_dc = jnp.where(ok, jnp.exp(-c), 0)
    return alpha, da_dc * dc_dc0 * g, da_dc * dc_dni


def pow_and_log(base, one_minus_base, p):
    """``safe_pow(base, 1 - base, p)`` (3.2, R6) and the log of its base, so that
    ``d lobe / dp = lobe log(base)`` (0 where the lobe is 0)."""
    ok = base > tiny(base) ** 0.5
    near_one = base >= 0.5
    log_small = jnp.log(jnp.where(ok & ~near_one, base, 1))
    log_near_one = jnp.log1p(-jnp.where(near_one, one_minus_base, 0))
    log_b = jnp.where(near_one, log_near_one, log_small)
    lobe = jnp.where(ok, jnp.exp(p * log_b), 0)
    return lobe, jnp.where(ok, log_b, 0)


def smoothstep_partials(x, a, b):
    """``smoothstep37(x, a, b)`` (3.7) and its derivatives in ``a`` and ``b``.

    ``t = (x - a)/(b - a)``: ``dt/da = (t - 1)/(b - a)``, ``dt/db = -t/(b - a)`` inside
    (0, 1), 0 where clamped or where ``a == b`` (a step); ``d(3t² - 2t³)/dt = 6t(1 - t)``.
    """
    width = b - a
    ok = width > eps(x) ** 2
    tr = safe_div(x - a, width, ok, 0)
    t = jnp.clip(tr, 0, 1)
    t = jnp.where(ok, t, (x > a).astype(t.dtype))
    inv_w = safe_div(jnp.ones_like(width), width, ok, 0)
    ds = 6 * t * (1 - t)  # 0 at the clamp (t = 0 or 1) and for a step
    return t * t * (3 - 2 * t), ds * (tr - 1) * inv_w, -ds * tr * inv_w


def _sum_to(x, shape):
    """Sum ``x`` down to ``shape`` (the reverse of broadcasting)."""
    x = jnp.asarray(x)
    if x.shape == tuple(shape):
        return x
    if x.ndim < len(shape):  # a gradient that does not vary over the pixels
        return jnp.broadcast_to(x, shape)
    lead = x.ndim - len(shape)
    axes = tuple(range(lead)) + tuple(
        lead + i for i, n in enumerate(shape) if n == 1 and x.shape[lead + i] != 1
    )
    return jnp.sum(x, axis=axes).reshape(shape) if axes else x.reshape(shape)


def _shifted_lobe(f: Features, P, N, T, E, L):
    """The lobe of (3.2) seen by the tilted tangent ``T_s`` (R30), the log of its base and
    its derivative in ``shift``: the one partial derivative this module does not write out
    (``T_s`` is a normalisation of ``T + shift N``), a forward-mode JVP of the lobe alone,
    per pixel."""

    def lobe_at(shift):
        Ts = specular_tangent(T, N, shift)
        sin_TsL, sin_TsE = sin_between(Ts, L)[0], sin_between(Ts, E)[0]
        base = specular_base(dot(Ts, L), dot(Ts, E), sin_TsL, sin_TsE, convention=f.convention)
        return pow_and_log(*base, P.p)

    (lobe, log_b), (dlobe, _) = jax.jvp(lobe_at, (P.shift,), (jnp.ones_like(P.shift),))
    return lobe, log_b, dlobe


def pixel_gradients(f: Features, gb: GBuffer, params, dirs, colors, fu, u):
    """Per-pixel gradients of ``sum(u * out)`` in the interpolated parameters ``P``
    (a dict by field, each ``(h, w)`` or broadcastable; absent = 0), ``fu_local`` and
    ``P`` itself."""
    N, T, E = hair_frame(gb.normal, gb.tangent, gb.view, gb.tangent_map if f.tangent_map else None)
    P, fu = local_params(f, params, fu, gb.wetness, gb.drying)  # (3.20), SPEC 5.2
    S = gb.skin if f.skin else gb.albedo
    alb = gb.albedo
    sin_TE, cTE = sin_between(T, E)
    cos_TE = dot(T, E)
    Ah = A_h(P.l, P.rb, P.rt)  # (3.9)
    DA = P.D * Ah
    EN = dot(E, N)
    aE, daE_dDA, daE_dni = alpha_f_partials(sin_TE, EN, DA, P.ni, finite_ni=f.finite_ni)
    view_terminator = f.surface_shadow and f.view_terminator  # R36
    if view_terminator:  # d x / d wview of the shifted cosine x = N.L + wview (1 - N.E+)
        dx_dw = 1 - jnp.clip(EN, 0.0, 1.0)
    grad = {n: 0.0 for n in FIELDS}
    g_aE = g_DA = g_ni = 0.0
    for i in range(f.n_lights):
        I = colors[i]
        gd = sum(u[k] * (I[k] * alb[k]) for k in range(3))  # d lambda / d(diffuse plane)
        gbs = sum(u[k] * I[k] for k in range(3))  # ... / d(specular plane)
        gs = gd if not f.skin else sum(u[k] * (I[k] * S[k]) for k in range(3))  # ... skin
        if f.cast_shadow:  # V_i scales light i's whole term (docs/model.md, cast shadows)
            V = gb.visibility[i]
            gd, gbs, gs = V * gd, V * gbs, V * gs
        L = normalize((dirs[i, 0], dirs[i, 1], dirs[i, 2]), (0.0, 0.0, 1.0))
        sin_TL, cTL = sin_between(T, L)
        NL = dot(N, L)
        aL, daL_dDA, daL_dni = alpha_f_partials(sin_TL, NL, DA, P.ni, finite_ni=f.finite_ni)
        lobe_k = f.specular and f.lobe_k  # R35 reads K too
        if f.directional or lobe_k:
            K = K_dihedral(cTL, cTE, sin_TL, sin_TE)  # (3.4)
        if f.directional:
            fd = (1 + K) / 2 * P.rho_reflect + (1 - K) / 2 * P.rho_transmit  # (3.5)
        else:
            fd = P.rho_reflect
        if f.surface_shadow:  # (3.6, 3.7), at the cosine shifted with the view (R36)
            x = terminator_cosine(NL, EN, P.wview) if view_terminator else NL
            sm, dsm_da, dsm_db = smoothstep_partials(x, P.wmin, P.wmax)
            fs = 1 + P.rho_surface * (sm - 1)
        else:
            fs = 1.0
        w = aE * (1 - P.s * aL) if f.hair_shadow else aE  # (3.18)
        c = (1 - aE) * (1 - aL)  # (3.17)
        g = w * (fd * fs)
        diff = P.Kd * sin_TL  # (3.1)
        # d/d g of g (Kd sin albedo + Ks lobe) . u, the terms of (3.8)
        G = gd * diff
        if f.specular:
            if f.shift:  # the lobe sees T_s (R30): d lobe / d shift by one JVP
                lobe, log_b, dlobe = _shifted_lobe(f, P, N, T, E, L)
            else:
                base = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, convention=f.convention)
                lobe, log_b = pow_and_log(*base, P.p)  # (3.2)
            if lobe_k:  # times ((1 + K)/2)^qK (R35), K of the unshifted T: shift-free
                kf, log_k = pow_and_log((1 + K) / 2, (1 - K) / 2, P.qK)
                lobe = lobe * kf
                if f.shift:
                    dlobe = dlobe * kf
            # the lobe's colour (1 - t) + t albedo (R29): its cotangent (1 - t) gbs + t gd
            gsp = gbs + P.tint * (gd - gbs) if f.tint else gbs
            if f.tint:
                grad["tint"] = grad["tint"] + g * (P.Ks * lobe) * (gd - gbs)
            gl = gsp * g * lobe
            if f.shift:
                grad["shift"] = grad["shift"] + gsp * g * (P.Ks * dlobe)
            grad["Ks"] = grad["Ks"] + gl
            grad["p"] = grad["p"] + gl * P.Ks * log_b  # d lobe / dp = lobe log(base)
            if lobe_k:  # d/dqK = lobe log((1 + K)/2)
                grad["qK"] = grad["qK"] + gl * P.Ks * log_k
            G = G + gsp * (P.Ks * lobe)
        grad["Kd"] = grad["Kd"] + gd * g * sin_TL  # (3.1)
        grad["Kdskin"] = grad["Kdskin"] + gs * c  # (3.16)
        gw = G * (fd * fs)
        X2 = 0.0  # d/d(w f_surface) of the second lobe's w f_surface Ks2 lobe2 . u (R32)
        if f.second_lobe:  # white, of the untilted T, outside f_dir
            base2 = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, convention=f.convention)
            lobe2, log_b2 = pow_and_log(*base2, P.p2)
            if f.facet:  # times ((1 + c)/2)^q2 (R34): d/dq2 = facet log((1 + c)/2)
                c2 = facet_cosine(L, E, T, N)
                facet, log_f = pow_and_log((1 + c2) / 2, (1 - c2) / 2, P.q2)
                lobe2 = lobe2 * facet
                grad["q2"] = grad["q2"] + gbs * (P.Ks2 * lobe2) * (w * fs) * log_f
            X2 = gbs * (P.Ks2 * lobe2)
            grad["Ks2"] = grad["Ks2"] + gbs * (w * fs) * lobe2
            grad["p2"] = grad["p2"] + X2 * (w * fs) * log_b2  # d lobe2 / dp2 = lobe2 log(b)
            gw = gw + X2 * fs
        gfd = G * w * fs
        if f.directional:  # (3.5)
            grad["rho_reflect"] = grad["rho_reflect"] + gfd * (1 + K) / 2
            grad["rho_transmit"] = grad["rho_transmit"] + gfd * (1 - K) / 2
        else:
            grad["rho_reflect"] = grad["rho_reflect"] + gfd
        if f.surface_shadow:  # (3.6): d f_surface = (sm - 1) d rho_surface + rho_surface d sm
            gfs = G * w * fd + X2 * w
            grad["rho_surface"] = grad["rho_surface"] + gfs * (sm - 1)
            grad["wmin"] = grad["wmin"] + gfs * P.rho_surface * dsm_da
            grad["wmax"] = grad["wmax"] + gfs * P.rho_surface * dsm_db
            if view_terminator:  # d sm / dx = -(d sm / da + d sm / db): a shift of all three
                grad["wview"] = grad["wview"] - gfs * P.rho_surface * (dsm_da + dsm_db) * dx_dw
        gc = gs * P.Kdskin
        if f.hair_shadow:  # (3.18): w = aE (1 - s aL)
            grad["s"] = grad["s"] - gw * aE * aL
            g_aE = g_aE + gw * (1 - P.s * aL) - gc * (1 - aL)
            g_aL = -gw * aE * P.s - gc * (1 - aE)
        else:
            g_aE = g_aE + gw - gc * (1 - aL)
            g_aL = -gc * (1 - aE)
        g_DA = g_DA + g_aL * daL_dDA
        g_ni = g_ni + g_aL * daL_dni
    g_DA = g_DA + g_aE * daE_dDA
    grad["ni"] = g_ni + g_aE * daE_dni
    # DA = D l (rb + rt) / 2 (3.9)
    grad["D"] = g_DA * Ah
    grad["l"] = g_DA * P.D * (P.rb + P.rt) / 2
    grad["rb"] = grad["rt"] = g_DA * P.D * P.l / 2
    return grad, fu, P


# Pixels a row summed in the one loop before the partial sums are added up: a float32 sum
# of a whole 1024² image in one sequential loop was off by 2e-3 (relative, measured).
_BLOCK = 16
# Outputs of one variadic reduction at most: XLA's CPU loop for 22 outputs ran 2.4x slower
# than two loops of 11 (measured at 256², a WetDry with a wetness map); 15 in one is fine.
_GROUP = 16


def _fold(f: Features, params, grad, fu_l, fu, gb):
    """The per-pixel gradients in ``P`` to the cotangents of ``params`` and ``fu``
    (3.20: ``dP/d dry = 1 - fu_local``, ``dP/d wet = fu_local``, ``dP/d fu_local =
    wet - dry``), each summed to its leaf's shape.

    Every sum down to a scalar is one variadic ``lax.reduce`` over the pixels: one loop
    that evaluates the per-pixel gradients once and accumulates them all (XLA's CPU
    backend otherwise runs one loop a sum and materialises every shared intermediate as
    an image plane: 2.5x the memory traffic, measured), into partial sums of ``_BLOCK``
    pixels, then summed; more than ``_GROUP`` sums are split into balanced loops.
    """
    dt = gb.dtype
    sides = ((None, params, grad),) if not f.wet_dry else ()
    g_fu = None
    if f.wet_dry:
        dry = {n: grad[n] * (1 - fu_l) if n in WET_FIELDS else grad[n] for n in FIELDS}
        wet = {n: grad[n] * fu_l if n in WET_FIELDS else 0.0 for n in FIELDS}
        sides = (("dry", params.dry, dry), ("wet", params.wet, wet))
        g_fu = sum(grad[n] * (getattr(params.wet, n) - getattr(params.dry, n)) for n in WET_FIELDS)
        if f.local_wetness:  # fu_local of SPEC 5.2, a per-pixel function of fu: its own JVP
            local = lambda x: local_params(f, params, x, gb.wetness, gb.drying)[1]  # noqa: E731
            _, dful = jax.jvp(local, (fu,), (jnp.ones_like(fu),))
            g_fu = g_fu * dful
    out = {}
    scalars = []  # (key, per-pixel plane) summed over every pixel
    for side, p, values in sides:
        for n in FIELDS:
            shape = jnp.shape(getattr(p, n))
            if shape == ():
                scalars.append(((side, n), values[n]))
            else:
                x = _sum_to(values[n], shape)
                out[side, n] = jnp.broadcast_to(x, shape).astype(dt)
    if g_fu is not None:
        scalars.append((("fu", None), g_fu))
    zero = [key for key, x in scalars if isinstance(x, float) and x == 0.0]
    out.update({key: jnp.zeros((), dt) for key in zero})  # a term the features leave out
    scalars = [(key, x) for key, x in scalars if key not in zero]
    h, w = gb.shape
    block = _BLOCK if w % _BLOCK == 0 else w
    size = -(-len(scalars) // -(-len(scalars) // _GROUP)) if scalars else 1  # balanced
    for start in range(0, len(scalars), size):
        group = scalars[start : start + size]
        planes = tuple(
            jnp.broadcast_to(jnp.asarray(x, dt), gb.shape).reshape(h, w // block, block)
            for _, x in group
        )
        zeros = tuple(jnp.zeros((), dt) for _ in planes)
        partial = jax.lax.reduce(
            planes, zeros, lambda a, b: tuple(x + y for x, y in zip(a, b)), (2,)
        )
        # the partial sums (one per `block` pixels) summed by XLA's own reduction
        out.update({key: jnp.sum(x) for (key, _), x in zip(group, partial)})

    def put(side, p):
        return _as_params(p, {n: out[side, n] for n in FIELDS})

    if not f.wet_dry:
        return put(None, params), None
    return WetDry(put("dry", params.dry), put("wet", params.wet)), out["fu", None]


def _as_params(like: FurParams, kw: dict) -> FurParams:
    """A FurParams cotangent (unflattened: the constructor's validation would refuse
    negative values); its leaves are the fields in ``FIELDS`` order."""
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like), [kw[n] for n in FIELDS])


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def radiance_hand(f: Features, gb: GBuffer, params, dirs, colors, fu):
    """lambda of (3.19) summed over the lights, before the mask (``radiance_one_pass``),
    with the hand-derived reverse mode of this module."""
    return radiance_one_pass(f, gb, params, dirs, colors, fu)


def _perturbed(tree) -> bool:
    return any(x.perturbed for x in jax.tree_util.tree_leaves(tree))


def _value(tree):
    return jax.tree_util.tree_map(lambda x: x.value, tree)


def _fwd(f, gb, params, dirs, colors, fu):
    geometry = _perturbed((gb, dirs, colors))
    fur = _perturbed((params, fu))
    gb, params, dirs, colors, fu = (_value(x) for x in (gb, params, dirs, colors, fu))
    out = radiance_one_pass(f, gb, params, dirs, colors, fu)
    # the inputs are the only residuals; () / None: which cotangents are asked for
    return out, (gb, params, dirs, colors, fu, () if fur else None, () if geometry else None)


def _bwd(f, res, u):
    gb, params, dirs, colors, fu, fur, geometry = res
    if isinstance(u, SymbolicZero):
        return None, None, None, None, None
    g_params = g_fu = None
    if fur is not None:  # the hand-derived part
        grad, fu_l, _ = pixel_gradients(f, gb, params, dirs, colors, fu, u)
        g_params, g_fu = _fold(f, params, grad, fu_l, fu, gb)
    if geometry is None:
        return None, g_params, None, None, g_fu
    _, vjp = jax.vjp(
        lambda gb_, d, c: radiance_one_pass(f, gb_, params, d, c, fu), gb, dirs, colors
    )
    g_gb, g_dirs, g_colors = vjp(u)
    return g_gb, g_params, g_dirs, g_colors, g_fu


radiance_hand.defvjp(_fwd, _bwd, symbolic_zeros=True)
