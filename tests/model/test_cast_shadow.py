"""Cast shadows in the shading (GBuffer.visibility; docs/model.md, "Cast shadows").

The promise: light ``i``'s whole term of (3.19), hair and skin, is multiplied by its
visibility ``V_i``. Expected values come from ``tests/reference.py``'s float64 model of one
pixel, a light at a time (which knows nothing of visibility), and from the identity it
implies: a light with ``V = 0`` is a light that is not there. Every kernel (one-pass,
channel-first beyond 16 lights, the hand adjoint, the native kernel) is checked.
"""

import dataclasses

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest
from conftest import pixel_gbuffer
from reference import shade_pixel

import jaxfur
from jaxfur import Features, FurParams, Light, shade
from jaxfur.model import _native

LIGHTS = (
    Light((0.4, 0.5, 0.8), (1.0, 0.9, 0.8)),
    Light((-0.3, 0.1, 0.9)),
    Light((0.0, -0.6, 0.5), (0.2, 0.4, 1.0)),
)


def _with_vis(gb, vis):
    return dataclasses.replace(gb, visibility=vis)  # (runs the checks: tree_at would not)


def _random_vis(gb, n, seed=0):
    v = np.random.default_rng(seed).uniform(0, 1, (n, *gb.shape))
    v[:, ::3] = 0.0  # whole rows in shadow and lit, beside partial values
    v[:, 1::5] = 1.0
    return jnp.asarray(v, gb.dtype)


N4 = [(0.1, 0.2, 1.0), (0.5, -0.2, 0.8), (0.0, 0.0, 1.0), (-0.3, 0.4, 0.7)]
T4 = [(1.0, 0.3, -0.1), (0.2, 1.0, 0.1), (1.0, 0.0, 0.0), (0.3, 0.2, 0.6)]
E4 = [(0.2, 0.1, 1.0), (0.0, 0.3, 1.0), (0.4, -0.2, 0.9), (0.1, 0.1, 1.0)]
VIS4 = np.array([[1.0, 0.0, 0.25, 0.7], [0.5, 1.0, 0.0, 0.1], [0.0, 0.3, 1.0, 0.9]])


def test_pixels_against_the_float64_reference():
    """Four pixels, three lights, partial visibilities: sum_i V_i lambda_i (reference)."""
    N, T, E, vis = N4, T4, E4, VIS4
    gb = _with_vis(pixel_gbuffer(N, T, E), jnp.asarray(vis[:, None, :]))
    assert gb.visibility.shape == (3, 1, 4)
    p = jaxfur.preset("tiger").dry
    pd = {k: float(getattr(p, k)) for k in jaxfur.FIELDS}
    out = np.asarray(shade(gb, p, LIGHTS))
    for j in range(4):
        ref = sum(
            vis[i, j]
            * np.asarray(
                shade_pixel(
                    N[j],
                    T[j],
                    E[j],
                    (0.5, 0.3, 0.2),
                    pd,
                    [(LIGHTS[i].direction, LIGHTS[i].color)],
                    specular=p.specular,
                )
            )
            for i in range(3)
        )
        np.testing.assert_allclose(out[:, 0, j], ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "dt", [jnp.float64, pytest.param(jnp.float32, marks=pytest.mark.extensive)]
)
def test_a_shadowed_light_is_a_light_not_there(sphere32, dt):
    """``V_i = 0`` everywhere equals shading without light ``i``; ``V = 1`` equals no plane."""
    gb, _ = sphere32
    gb = gb.astype(dt)
    p = jaxfur.preset("dalmatian").astype(dt)
    ones = jnp.ones((3, *gb.shape), dt)
    tol = 1e-12 if dt == jnp.float64 else 2e-6
    plain = shade(gb, p, LIGHTS, fu=0.4)
    np.testing.assert_allclose(shade(_with_vis(gb, ones), p, LIGHTS, fu=0.4), plain, atol=tol)
    off = ones.at[1].set(0.0)
    without = shade(gb, p, (LIGHTS[0], LIGHTS[2]), fu=0.4)
    np.testing.assert_allclose(shade(_with_vis(gb, off), p, LIGHTS, fu=0.4), without, atol=tol)


def test_every_kernel_agrees(sphere64):
    """One-pass (shade's value) and the native kernel give the same image. (The other
    layouts: the channel-first scan beyond 16 lights in ``test_beyond_sixteen_lights``, the
    per-pixel one of the JVP in the gradients against the hand adjoint below.)"""
    gb, _ = sphere64
    vis = _random_vis(gb, 3)
    gbv = _with_vis(gb, vis)
    p = jaxfur.preset("tiger")
    f = Features.of(gbv, p, 3)
    assert f.cast_shadow and not Features.of(gb, p, 3).cast_shadow
    a = shade(gbv, p, LIGHTS, fu=0.3)
    # the native kernel computes the cast shadows itself (tests/model/test_native.py)
    if _native.native_available():
        assert _native.out_of_scope(gbv.astype(jnp.float32), p) is None
    d = shade(gbv.astype(jnp.float32), p, LIGHTS, fu=0.3, kernel="native")
    np.testing.assert_allclose(d, a, atol=2e-6)


def test_beyond_sixteen_lights(sphere64):
    """18 lights (shade's scan): six copies of the three, the visibility with them."""
    gb, _ = sphere64
    vis = _random_vis(gb, 3)
    p = jaxfur.preset("tiger")
    a = shade(_with_vis(gb, vis), p, LIGHTS, fu=0.3)
    c = shade(_with_vis(gb, jnp.concatenate([vis] * 6)), p, LIGHTS * 6, fu=0.3)
    np.testing.assert_allclose(c, 6 * np.asarray(a), atol=1e-11)


def _reference_loss(w, vis, pd):
    """sum(w * lambda) with lambda = sum_i V_i lambda_i of tests/reference.py, float64."""
    total = 0.0
    for i, li in enumerate(LIGHTS):
        for j in range(4):
            term = shade_pixel(N4[j], T4[j], E4[j], (0.5, 0.3, 0.2), pd, [(li.direction, li.color)])
            total += vis[i, j] * float(np.dot(w[:, 0, j], np.asarray(term)))
    return total


def test_gradients_against_the_float64_reference():
    """Reverse mode through the hand adjoint (``adjoint="hand"``: the parameters by hand,
    the visibility planes by JAX's own derivative of the one-pass kernel) against the
    float64 reference: central differences in each parameter, and in a visibility plane
    that light's term (linear), finite at V = 0. (JAX's own reverse mode: the fit tests.)"""
    gb = _with_vis(pixel_gbuffer(N4, T4, E4), jnp.asarray(VIS4[:, None, :]))
    p = jaxfur.preset("tiger").dry
    w = np.random.default_rng(2).normal(size=(3, *gb.shape))

    def loss(params, vis):
        return jnp.sum(w * shade(_with_vis(gb, vis), params, LIGHTS, adjoint="hand"))

    g_p, g_vis = jax.jit(jax.grad(loss, argnums=(0, 1)))(p, gb.visibility)
    pd = {k: float(getattr(p, k)) for k in jaxfur.FIELDS}
    for name in jaxfur.FIELDS:
        if not np.isfinite(pd[name]):
            continue
        h = 1e-6 * max(1.0, abs(pd[name]))
        up, down = dict(pd, **{name: pd[name] + h}), dict(pd, **{name: pd[name] - h})
        fd = (_reference_loss(w, VIS4, up) - _reference_loss(w, VIS4, down)) / (2 * h)
        np.testing.assert_allclose(float(getattr(g_p, name)), fd, rtol=1e-6, atol=1e-8)
    g_vis = np.asarray(g_vis)
    assert np.isfinite(g_vis).all()
    for i, li in enumerate(LIGHTS):
        for j in range(4):
            term = shade_pixel(N4[j], T4[j], E4[j], (0.5, 0.3, 0.2), pd, [(li.direction, li.color)])
            expect = float(np.dot(w[:, 0, j], np.asarray(term)))
            np.testing.assert_allclose(g_vis[i, 0, j], expect, rtol=1e-12, atol=1e-15)


def test_bad_visibility_planes(sphere64):
    gb, _ = sphere64
    h, w = gb.shape
    # under the test-time jaxtyping hook the named-axis check fires first, naming the field
    with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="visibility"):
        _with_vis(gb, jnp.ones((3, 2, 2)))
    with pytest.raises(ValueError, match="visibility holds 1.5; values must lie in"):
        _with_vis(gb, jnp.full((3, h, w), 1.5))
    with pytest.raises(ValueError, match="2 planes for 3 lights"):
        shade(_with_vis(gb, jnp.ones((2, h, w))), FurParams(), LIGHTS)
