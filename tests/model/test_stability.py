"""Stiff and extreme cases: finite, bounded values and finite gradients, float32 vs float64."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import pixel_gbuffer, unit
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from stability_cases import CASES, tangent_map_case

from jaxfur import FIELDS, FurParams, Light, WetDry, shade

ALBEDO = (0.6, 0.4, 0.2)
COLOR = (1.0, 0.9, 0.7)


def _scene(name, dtype, mirror=False):
    pix, L, ov, bound = CASES[name]
    N, T, E = zip(*pix)
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=dtype)
    p = FurParams(**ov, specular="mirror" if mirror else "goldman").astype(dtype)
    return gb, p, [Light(tuple(L), COLOR)], bound


def _energy_bound(p, lights):
    """lambda <= sum_i I_i max(max(rho) (Kd albedo + Ks), Kdskin skin) (3.8, 3.16-3.19)."""
    rho = max(float(p.rho_reflect), float(p.rho_transmit))
    per = np.maximum(
        rho * (float(p.Kd) * np.array(ALBEDO) + float(p.Ks)), float(p.Kdskin) * np.array(ALBEDO)
    )
    return sum(np.asarray(l.color) * per for l in lights)


def _all_finite(tree):
    return all(bool(jnp.isfinite(x).all()) for x in jax.tree_util.tree_leaves(tree))


def _loss(p, gb, lights):
    w = jnp.asarray([0.3, 0.5, 0.2], gb.dtype)[:, None, None]
    return (shade(gb, p, lights) * w).sum()


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("mirror", [False, True], ids=["goldman", "mirror"])
@pytest.mark.parametrize("name", CASES)
def test_values_and_gradients_finite_and_bounded(name, mirror, dtype):
    gb, p, lights, _ = _scene(name, dtype, mirror)
    out = np.asarray(shade(gb, p, lights))
    assert np.isfinite(out).all()
    assert (out >= 0).all()
    assert (out <= _energy_bound(p, lights)[:, None, None] * (1 + 1e-6)).all()
    # reverse mode: every FurParams field and the G-buffer vectors
    g_p, g_gb = jax.grad(_loss, argnums=(0, 1))(p, gb, lights)
    assert _all_finite(g_p), {n: getattr(g_p, n) for n in FIELDS}
    assert _all_finite((g_gb.normal, g_gb.tangent, g_gb.view))
    # forward mode (what a Levenberg-Marquardt Jacobian uses): all fields at once
    tangent = jax.tree_util.tree_map(jnp.ones_like, p)
    _, dout = jax.jvp(lambda q: shade(gb, q, lights), (p,), (tangent,))
    assert bool(jnp.isfinite(dout).all())


@pytest.mark.parametrize("name", CASES)
def test_float32_agrees_with_float64(name):
    gb32, p32, lights, bound = _scene(name, jnp.float32)
    gb64, p64, _, _ = _scene(name, jnp.float64)
    a = np.asarray(shade(gb32, p32, lights), np.float64)
    b = np.asarray(shade(gb64, p64, lights))
    assert np.abs(a - b).max() <= bound


def test_zero_tangent_map_texels_fall_back_to_the_mesh_tangent():
    grey, near = tangent_map_case()
    N, T, E = [[0, 0, 1.0]] * 2, [[1.0, 0, 0]] * 2, [[0.2, 0.3, 0.9]] * 2
    lights = [Light((0.3, 0.1, 0.9))]
    p = FurParams().astype(jnp.float64)
    with_map = pixel_gbuffer(N, T, E, tangent_map=[grey, near])
    plain = pixel_gbuffer(N, T, E)
    np.testing.assert_allclose(
        np.asarray(shade(with_map, p, lights)), np.asarray(shade(plain, p, lights)), rtol=1e-14
    )
    g = jax.grad(lambda gb: shade(gb, p, lights).sum())(with_map)
    assert _all_finite(g)


def test_zero_lights_gradients_are_zero():
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1])
    g = jax.grad(lambda p: shade(gb, p, []).sum())(FurParams().astype(jnp.float64))
    assert all(float(getattr(g, n)) == 0 for n in FIELDS)


@pytest.mark.parametrize("fu", [0.0, 1.0])
@pytest.mark.parametrize("drying", [False, True])
def test_gradient_in_fu_at_the_ends(sphere32, fu, drying):
    gb, lights = sphere32
    wd = WetDry.default()
    g = jax.grad(lambda f, q: shade(gb, q, lights, fu=f, drying=drying).sum(), argnums=(0, 1))(
        jnp.float32(fu), wd
    )
    assert _all_finite(g)


# -- properties over random, often degenerate inputs ----------------------------------------

axis_or_random = st.one_of(
    st.sampled_from(
        [
            (0, 0, 1.0),
            (0, 0, -1.0),
            (1.0, 0, 0),
            (0, 1.0, 0),
            (0.0, 0, 0),
            (1, 1, 1e-8),
            (1, 0, -1e-8),
        ]
    ),
    st.tuples(*[st.floats(-1, 1) for _ in range(3)]),
)


@given(
    N=axis_or_random,
    T=axis_or_random,
    E=axis_or_random,
    L=axis_or_random.filter(lambda v: np.linalg.norm(v) > 1e-3),
    Ks=st.sampled_from([0.0, 0.15, 1.0]),
    p=st.sampled_from([1e-3, 1.0, 10.0, 1e4]),
    ni=st.sampled_from([1.0, 10.0, 1e6, math.inf]),
    D=st.sampled_from([1e-6, 5.0, 1e4]),
)
def test_property_finite_and_energy_bounded(N, T, E, L, Ks, p, ni, D):
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float32)
    params = FurParams(Ks=Ks, p=p, ni=ni, D=D)
    lights = [Light(L, COLOR)]
    out = np.asarray(shade(gb, params, lights))
    assert np.isfinite(out).all() and (out >= 0).all()
    assert (out <= _energy_bound(params, lights)[:, None, None] * (1 + 1e-5)).all()
    g = jax.grad(_loss, argnums=(0, 1))(params, gb, lights)
    assert _all_finite(g)


# -- gradients against finite differences at interior points (float64) ---------------------


def _interior_pixels(k, seed=0):
    """Random pixels away from every kink of the model (smoothstep ends, clamps, K's pole)."""
    rng = np.random.default_rng(seed)
    N, T, E = [], [], []
    L = unit([0.3, 0.4, 0.85])
    for _ in range(100_000):
        if len(N) == k:
            break
        n = unit(rng.normal(size=3))
        t, e = unit(rng.normal(size=3) + 0.2 * n), unit(rng.normal(size=3) + 2 * n)
        sTL, sTE = np.linalg.norm(np.cross(t, L)), np.linalg.norm(np.cross(t, e))
        base = t @ L * (t @ e) + sTL * sTE
        nl = n @ L
        if min(sTL, sTE) > 0.2 and e @ n > 0.3 and 0.1 < base < 0.95 and -0.05 < nl < 0.25:
            N.append(n), T.append(t), E.append(e)
    assert len(N) == k, "rejection sampling found too few interior pixels"
    return N, T, E, L


def test_check_grads_params_and_vectors():
    N, T, E, L = _interior_pixels(6)
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64)
    p = FurParams(wmin=-0.1, wmax=0.3).astype(jnp.float64)
    lights = [Light(tuple(L), COLOR)]
    check_grads(
        lambda q: _loss(q, gb, lights),
        (p,),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
        eps=1e-6,
    )
    for field in ("normal", "tangent", "view"):

        def f(v, field=field):
            return _loss(p, eqx_replace(gb, field, v), lights)

        check_grads(
            f, (getattr(gb, field),), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-6, eps=1e-6
        )


def test_check_grads_wetdry_fu_and_ni_inf():
    N, T, E, L = _interior_pixels(4, seed=1)
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64)
    lights = [Light(tuple(L), COLOR)]
    wd = WetDry.default().astype(jnp.float64)
    check_grads(
        lambda fu: shade(gb, wd, lights, fu=fu).sum(),
        (jnp.float64(0.4),),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-6,
    )
    p = FurParams(ni=math.inf).astype(jnp.float64)
    check_grads(
        lambda q: _loss(q, gb, lights),
        (p,),
        order=1,
        modes=("rev",),
        atol=1e-6,
        rtol=1e-6,
        eps=1e-6,
    )
    # through a wetness map (local wetness strictly inside (0, 1), away from Table 3.1's kinks)
    wet = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64, wetness=[0.0, 0.1, 0.2, 0.3])
    # (w.r.t. fu: perturbing a WetDry's tied fields independently would leave the model)
    check_grads(
        lambda fu: shade(wet, wd, lights, fu=fu).sum(),
        (jnp.float64(0.4),),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-6,
    )
    wet_dry = jax.grad(lambda fu: shade(wet, wd, lights, fu=fu).sum())(jnp.float64(0.4))
    plain_dry = jax.grad(lambda fu: shade(gb, wd, lights, fu=fu).sum())(jnp.float64(0.4))
    assert float(wet_dry) != float(plain_dry)  # the map changes the derivative


def eqx_replace(gb, field, value):
    import equinox as eqx

    return eqx.tree_at(lambda g: getattr(g, field), gb, value)
