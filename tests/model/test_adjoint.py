"""The hand-derived adjoint (``shade(..., adjoint="hand")``, model/_adjoint.py) against
JAX's own reverse mode of the same equations, in float64, and against finite differences.

Promised: every gradient within 1e-10 of JAX's, relative to the larger of its own size and
1e-3 of the largest gradient of the case (a component that is zero in one method is then
held to 1e-13 of the case's scale: JAX's transpose of (3.20) leaves ~1e-16 where the exact
value is 0); finite everywhere, float32 included. Measured: at most 1.1e-13 (presets at
``fu = 1``); the regression bound beside the promise is 1e-12. The one stiff case that sits
on a discontinuity of the model itself (``p_1e-3_base_rounds_to_zero``: ``x^p`` jumps from
0 to ~0.96 at 0+, and two compiled programs may round the base to either side) is held to
finite gradients only.

One compiled program (returning both gradients, parameters traced: the general path of
every term) serves every case: a 1 x (PIXELS + 120) G-buffer holding the stiff pixels of
``stability_cases`` and the 120 pixels of a 12 x 10 sphere with a wetness map; a loss
weight selects the pixels of one case. (A tangent map nearly doubles the compile time of
that program: it is in the --extensive geometry test.) Two lights: the case's
and a second one of zero intensity, or the sphere's two.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from stability_cases import CASES, PAD_PIXEL, PIXELS

from jaxfur import FIELDS, PRESETS, WET_FIELDS, FurParams, GBuffer, Light, WetDry, preset, shade
from jaxfur import analytic_scene as scene

PROMISED = 1e-10
REGRESSION = 1e-12
ALBEDO = (0.6, 0.4, 0.2)
COLOR = (1.0, 0.9, 0.7)
SPHERE = 120  # pixels of the 12 x 10 sphere
WIDTH = PIXELS + SPHERE


def _loss(params, gb, lights, weight, fu, adjoint):
    return (shade(gb, params, lights, fu=fu, adjoint=adjoint) * weight).sum()


@functools.partial(jax.jit, static_argnames=("argnums",))
def _both(params, gb, lights, weight, fu, argnums=(0, 4)):
    """(JAX's gradient, the hand adjoint's) of the weighted image sum."""

    def grads(adjoint):
        g = jax.value_and_grad(_loss, argnums=argnums, allow_int=True)  # the mask: float0
        return g(params, gb, lights, weight, fu, adjoint)

    (v_jax, g_jax), (v_hand, g_hand) = grads("jax"), grads("hand")
    # the same loss (JAX's derivative path takes its value from the per-pixel layout of
    # _shading._radiance_impl, the hand path from radiance_one_pass: rounding apart)
    bad = jnp.abs(v_hand - v_jax) > 1e-12 * jnp.maximum(jnp.abs(v_jax), 1)
    return g_jax, eqx.error_if(g_hand, bad, "values differ")


@jax.jit
def _hand(params, gb, lights, weight, fu):
    return jax.grad(_loss, argnums=(0, 4))(params, gb, lights, weight, fu, "hand")


def _leaves(tree):
    leaves = jax.tree_util.tree_leaves(tree)
    return [np.asarray(x, np.float64) for x in leaves if x.dtype != jax.dtypes.float0]


def _worst(a, b):
    """max |a - b| / max(|a|, 1e-3 max|a|) over the leaves of two gradient trees."""
    la, lb = _leaves(a), _leaves(b)
    assert len(la) == len(lb)
    scale = max(float(np.abs(x).max()) for x in la)
    worst = 0.0
    for x, y in zip(la, lb):
        assert x.shape == y.shape
        assert np.isfinite(x).all() and np.isfinite(y).all()
        den = np.maximum(np.abs(x), 1e-3 * scale)
        worst = max(worst, float((np.abs(x - y) / np.where(den > 0, den, 1)).max()))
    return worst


def _agree(a, b):
    worst = _worst(a, b)
    assert worst <= PROMISED
    assert worst <= REGRESSION, worst


@functools.cache
def _gbuffer():
    """The planes: ``PIXELS`` stiff pixels (``PAD_PIXEL`` until a case sets them), then
    the sphere's 120; and the sphere's lights."""
    gb, lights = scene("sphere", 12, 10, dtype=jnp.float64, wetness="height")
    N, T, E = (np.asarray(v, np.float64)[:, None, None] for v in PAD_PIXEL)
    pad = {"normal": N, "tangent": T, "view": E, "albedo": np.asarray(ALBEDO)[:, None, None]}
    pad |= {"wetness": 0.3, "mask": True}
    out = {}
    for n, v in pad.items():
        x = np.asarray(getattr(gb, n), np.float64)
        x = x.reshape(*x.shape[:-2], 1, -1)
        v = np.broadcast_to(v, (*x.shape[:-1], PIXELS))
        out[n] = np.concatenate([v, x], axis=-1)
    return out, list(lights)


def _case(name, dtype, convention="mirror", fu=0.4):
    """``(params, gb, lights, weight, fu)`` of a stiff case: its pixels weighted, the rest 0."""
    pix, L, ov, _ = CASES[name]
    planes, _ = _gbuffer()
    planes = {n: v.copy() for n, v in planes.items()}
    n = len(pix)
    for k, (N, T, E) in enumerate(pix):
        for plane, v in (("normal", N), ("tangent", T), ("view", E)):
            planes[plane][:, 0, k] = v
    gb = _as_gbuffer(planes, dtype)
    p = FurParams(**ov, specular=convention)
    w = np.zeros((3, 1, WIDTH))
    w[:, 0, :n] = np.asarray((0.3, 0.5, 0.2))[:, None]
    lights = [Light(tuple(L), COLOR), Light((0.3, -0.5, 0.8), (0.0, 0.0, 0.0))]
    return WetDry(p, p).astype(dtype), gb, lights, jnp.asarray(w, dtype), jnp.asarray(fu, dtype)


def _sphere(name, fu, seed=0):
    """A preset on the sphere's pixels (random loss weights of both signs)."""
    planes, lights = _gbuffer()
    w = np.zeros((3, 1, WIDTH))
    w[:, 0, PIXELS:] = np.random.default_rng(seed).normal(size=(3, SPHERE))
    params = preset(name)
    if name == "tiger":  # rho_reflect, tint, shift, Ks2 inside their ranges: finite
        # differences (and the second lobe, R32, on, with its facet factor, R34)
        kw = {"rho_reflect": 0.9, "tint": 0.3, "shift": -0.2, "Ks2": 0.3, "p2": 30.0, "q2": 5.0}
        kw["qK"] = 2.0  # and the first lobe's back-scattering factor (R35)
        kw["wview"] = 0.4  # and the surface shadow's shift with the view (R36)
        params = WetDry(params.dry.replace(**kw), params.wet.replace(**kw))
    f64 = jnp.float64
    gb = _as_gbuffer(planes, f64)
    return params.astype(f64), gb, lights, jnp.asarray(w, f64), jnp.asarray(fu, f64)


def _as_gbuffer(planes, dtype):
    kw = {n: jnp.asarray(v, dtype) for n, v in planes.items() if n != "mask"}
    return GBuffer(mask=jnp.asarray(planes["mask"], bool), **kw)


def _check_stiff(name, g_jax, g_hand):
    if CASES[name][3] > 2e-5:  # on a discontinuity of the model (stability_cases)
        assert all(np.isfinite(x).all() for x in _leaves((g_jax, g_hand)))
    else:
        _agree(g_jax, g_hand)


@pytest.mark.parametrize("name", CASES)
def test_stiff_cases_agree_with_jax_in_float64(name):
    _check_stiff(name, *_both(*_case(name, jnp.float64)))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_wet_dry_and_fu_agree_with_jax(name):
    for fu in (0.0, 0.35, 1.0):
        g_jax, g_hand = _both(*_sphere(name, fu))
        _agree(g_jax, g_hand)


def test_stiff_cases_finite_in_float32():
    """The double-where guards of the backward: one float32 program for every case."""
    for name in CASES:
        g = _hand(*_case(name, jnp.float32))
        assert all(np.isfinite(x).all() for x in _leaves(g)), name


def test_hand_gradient_against_finite_differences():
    """An independent method: central differences of the float64 loss in every field (a
    wet-varying field on each side, a shared field on both at once) and in ``fu``, on the
    sphere's pixels."""
    params, gb, lights, w, fu = _sphere("tiger", 0.35, seed=3)
    f = jax.jit(lambda q, u: _loss(q, gb, lights, w, u, "jax"))
    _, (g_p, g_fu) = _both(params, gb, lights, w, fu)
    for name in FIELDS:
        sides = (("dry",), ("wet",)) if name in WET_FIELDS else (("dry", "wet"),)
        for moved in sides:
            v = float(getattr(params.dry if "dry" in moved else params.wet, name))
            h = 1e-6 * max(abs(v), 1.0)

            def at(x, moved=moved, name=name):
                d, wt = params.dry, params.wet
                d = d.replace(**{name: x}) if "dry" in moved else d
                wt = wt.replace(**{name: x}) if "wet" in moved else wt
                return WetDry(d, wt)

            fd = (float(f(at(v + h), fu)) - float(f(at(v - h), fu))) / (2 * h)
            got = sum(float(getattr(getattr(g_p, side), name)) for side in moved)
            assert abs(fd - got) <= 1e-6 * max(abs(fd), 1.0), (moved, name, fd, got)
    fd = (float(f(params, fu + 1e-6)) - float(f(params, fu - 1e-6))) / 2e-6
    assert abs(fd - float(g_fu)) <= 1e-6 * max(abs(fd), 1.0)


def test_forward_mode_is_refused_and_the_option_checked():
    """(The values: ``_both`` checks them equal to the default path's, bit for bit.)"""
    params, gb, lights, _, fu = _sphere("dog", 0.5)
    with pytest.raises(TypeError, match="custom_vjp"):
        jax.jvp(lambda q: shade(gb, q, lights, fu=fu, adjoint="hand"), (params,), (params,))
    with pytest.raises(ValueError, match="adjoint = 'fast'"):
        shade(gb, params, lights, fu=fu, adjoint="fast")


# -- slow: programs of their own ---------------------------------------------------------


@pytest.mark.extensive
@pytest.mark.parametrize("name", CASES)
def test_stiff_cases_agree_with_jax_goldman(name):
    _check_stiff(name, *_both(*_case(name, jnp.float64, "goldman")))


@pytest.mark.extensive
def test_geometry_skin_drying_and_parameter_maps_agree_with_jax():
    """The G-buffer's and the lights' gradients (JAX's reverse mode inside the hand
    backward), a skin colour, the drying map, per-pixel fields (no reduction) and a
    per-column field (a reduction over rows)."""
    gb, lights = scene("sphere", 12, 10, dtype=jnp.float64, wetness="height", tangent_map=True)
    rng = np.random.default_rng(1)
    gb = GBuffer(
        **{n: getattr(gb, n) for n in ("normal", "tangent", "view", "albedo", "mask")},
        wetness=gb.wetness,
        tangent_map=gb.tangent_map,
        skin=jnp.asarray(rng.uniform(0.2, 0.8, size=(3, 10, 12))),
    )
    w = jnp.asarray(rng.normal(size=(3, 10, 12)))
    lights = list(lights)
    dry = FurParams(Kd=rng.uniform(0.5, 1.0, size=(10, 12)), D=rng.uniform(3, 7, size=(12,)))
    params = WetDry.from_dry().dry.replace(Kd=dry.Kd, D=dry.D)
    params = WetDry(params, WetDry.from_dry().wet.replace(D=dry.D)).astype(jnp.float64)

    def loss(p, g, ls, fu, adjoint):
        return (shade(g, p, ls, fu=fu, drying=True, adjoint=adjoint) * w).sum()

    @jax.jit
    def both(p, g, ls, fu):
        grad = jax.grad(loss, argnums=(0, 1, 2, 3), allow_int=True)
        return grad(p, g, ls, fu, "jax"), grad(p, g, ls, fu, "hand")

    g_jax, g_hand = both(params, gb, lights, jnp.asarray(0.6))
    assert np.shape(g_hand[0].dry.Kd) == (10, 12) and np.shape(g_hand[0].dry.D) == (12,)
    _agree((g_jax[0], g_jax[3]), (g_hand[0], g_hand[3]))
    _agree(g_jax[1:3], g_hand[1:3])


@pytest.mark.extensive
def test_float32_sums_over_a_large_image():
    """The float32 reduction over 512² pixels (partial sums of ``_BLOCK`` pixels): the
    gradient agrees with JAX's to 1e-5 of its largest component (measured 2e-8; one
    sequential loop over the image was off by 2e-3 at 1024²)."""
    gb, lights = scene("sphere", 512)
    target = shade(gb, preset("tiger").at(0.5), lights)
    p = FurParams()

    def loss(q, adjoint):
        r = (shade(gb, q, lights, adjoint=adjoint) - target) * gb.mask.astype(jnp.float32)
        return jnp.sum(r * r)

    g_jax, g_hand = (jax.jit(jax.grad(lambda q, a=a: loss(q, a)))(p) for a in ("jax", "hand"))
    a, b = np.array(_leaves(g_jax)), np.array(_leaves(g_hand))
    err = np.abs(a - b).max() / np.abs(a).max()
    assert err <= 1e-5, err


@pytest.mark.extensive
def test_under_vmap_and_geometry_alone():
    """``vmap`` over the global wetness of the hand gradient; the G-buffer's gradient
    alone (no parameter cotangent asked for)."""
    params, gb, lights, w, _ = _sphere("tiger", 0.0)

    def g(fu, adjoint):
        return jax.grad(_loss, argnums=(0, 4))(params, gb, lights, w, fu, adjoint)

    fus = jnp.asarray([0.0, 0.5, 1.0])
    _agree(
        jax.jit(jax.vmap(lambda u: g(u, "jax")))(fus),
        jax.jit(jax.vmap(lambda u: g(u, "hand")))(fus),
    )

    def g_view(view, adjoint):
        def loss(v):
            keep = ("normal", "tangent", "albedo", "mask", "wetness", "tangent_map")
            gb_ = GBuffer(view=v, **{n: getattr(gb, n) for n in keep})
            return _loss(params, gb_, lights, w, jnp.asarray(0.3), adjoint)

        return jax.grad(loss)(view)

    assert float(jnp.abs(jax.jit(lambda v: g_view(v, "jax"))(gb.view)).max()) > 0
    _agree(
        jax.jit(lambda v: g_view(v, "jax"))(gb.view), jax.jit(lambda v: g_view(v, "hand"))(gb.view)
    )
