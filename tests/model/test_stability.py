"""Stiff and extreme cases: finite, bounded values and finite gradients, float32 vs float64.

Every case of ``stability_cases.CASES`` is padded to ``PIXELS`` pixels with a benign pixel
(weight 0 in the loss, left out of every assertion), so that one compiled derivative program
per (dtype, specular convention) serves all cases; each case keeps its own assertions.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import pixel_gbuffer, unit
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_jvp, check_vjp
from stability_cases import CASES, PAD_PIXEL, PIXELS, tangent_map_case

from jaxfur import FIELDS, FurParams, Light, WetDry, shade

ALBEDO = (0.6, 0.4, 0.2)
COLOR = (1.0, 0.9, 0.7)
CHANNELS = (0.3, 0.5, 0.2)  # the loss' channel weights


def _padded_scene(name, dtype, convention):
    """The case's pixels, then ``PAD_PIXEL`` up to ``PIXELS``; ``(gb, p, lights, n, bound)``."""
    pix, L, ov, bound = CASES[name]
    n = len(pix)
    N, T, E = zip(*(list(pix) + [PAD_PIXEL] * (PIXELS - n)))
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=dtype)
    p = FurParams(**ov, specular=convention).astype(dtype)
    return gb, p, [Light(tuple(L), COLOR)], n, bound


def _energy_bound(p, lights):
    """lambda <= sum_i I_i max(max(rho) (Kd albedo + Ks), Kdskin skin) (3.8, 3.16-3.19)."""
    rho = max(float(p.rho_reflect), float(p.rho_transmit))
    per = np.maximum(
        rho * (float(p.Kd) * np.array(ALBEDO) + float(p.Ks)), float(p.Kdskin) * np.array(ALBEDO)
    )
    return sum(np.asarray(l.color) * per for l in lights)


def _all_finite(tree):
    return all(bool(jnp.isfinite(x).all()) for x in jax.tree_util.tree_leaves(tree))


def _weights(dtype, n=None, k=None):
    """``(3, 1, k)`` loss weights: the channel weights on the first ``n`` pixels, 0 after."""
    w = np.asarray(CHANNELS)[:, None, None] * np.ones((1, 1, k or 1))
    if n is not None:
        w[:, :, n:] = 0
    return jnp.asarray(w, dtype)


def _loss(p, gb, lights, weight):
    return (shade(gb, p, lights) * weight).sum()


_loss_jit = jax.jit(_loss)
_grad_jit = jax.jit(jax.grad(_loss, argnums=(0, 1)))


@jax.jit
def _derivatives(p, gb, lights, weight):
    """Reverse mode in every FurParams field and the G-buffer vectors; forward mode (what a
    Levenberg-Marquardt Jacobian uses) in all fields at once. Traced parameters: the
    general program (every term)."""
    g_p, g_gb = jax.grad(_loss, argnums=(0, 1))(p, gb, lights, weight)
    tangent = jax.tree_util.tree_map(jnp.ones_like, p)
    _, dout = jax.jvp(lambda q: shade(gb, q, lights), (p,), (tangent,))
    return g_p, (g_gb.normal, g_gb.tangent, g_gb.view), dout


@functools.cache
def _values(name, convention, dtype):
    """Values of one case (the program specialised to the case's concrete parameters, as a
    user gets it), restricted to the case's own pixels; computed once."""
    gb, p, lights, n, bound = _padded_scene(name, dtype, convention)
    out = np.asarray(shade(gb, p, lights))[:, :, :n]
    return {"gb": gb, "p": p, "lights": lights, "n": n, "bound": bound, "out": out}


@functools.cache
def _case(name, convention, dtype):
    """``_values`` and the derivatives of one case, restricted to the case's own pixels;
    computed once (test_float32_agrees_with_float64 needs only the values: the derivative
    programs of the printed convention are compiled only with --extensive)."""
    v = _values(name, convention, dtype)
    gb, p, lights, n = v["gb"], v["p"], v["lights"], v["n"]
    g_p, g_vec, dout = _derivatives(p, gb, lights, _weights(dtype, n, PIXELS))
    g_vec = tuple(np.asarray(x)[:, :, :n] for x in g_vec)
    return {**v, "g_p": g_p, "g_vec": g_vec, "dout": np.asarray(dout)[:, :, :n]}


@pytest.mark.parametrize(
    ("convention", "dtype"),
    [
        # the printed convention (not the default): its own compiled programs, so at the
        # stiff cases with --extensive only (the suite's 4-minute limit); the default suite
        # checks it against the float64 reference (test_shading.py) and GLSL (parity)
        pytest.param("goldman", jnp.float32, id="goldman-f32", marks=pytest.mark.extensive),
        pytest.param("goldman", jnp.float64, id="goldman-f64", marks=pytest.mark.extensive),
        pytest.param("mirror", jnp.float32, id="mirror-f32"),
        # its own compiled programs; in the default suite JAX's float64 gradients of the
        # mirror form on every stiff case are compared with the hand adjoint's
        # (test_adjoint.py), and checked against finite differences on interior pixels
        # (test_check_grads_params_and_vectors)
        pytest.param("mirror", jnp.float64, id="mirror-f64", marks=pytest.mark.extensive),
    ],
)
@pytest.mark.parametrize("name", CASES)
def test_values_and_gradients_finite_and_bounded(name, convention, dtype):
    c = _case(name, convention, dtype)
    out = c["out"]
    assert np.isfinite(out).all()
    assert (out >= 0).all()
    assert (out <= _energy_bound(c["p"], c["lights"])[:, None, None] * (1 + 1e-6)).all()
    assert _all_finite(c["g_p"]), {n: getattr(c["g_p"], n) for n in FIELDS}
    assert _all_finite(c["g_vec"])
    assert np.isfinite(c["dout"]).all()


@pytest.mark.parametrize("name", CASES)
def test_float32_agrees_with_float64(name):
    a = _values(name, "goldman", jnp.float32)
    b = _values(name, "goldman", jnp.float64)
    assert np.abs(a["out"].astype(np.float64) - b["out"]).max() <= a["bound"]


@pytest.mark.extensive  # the test harness's own padding, programs of their own
def test_padding_does_not_change_a_case():
    """The padded program computes each case's pixels as the unpadded one does (cases of
    one pixel, parameters and lights as the property test below builds them: its program)."""
    convention = FurParams().specular  # the default, as in the property test
    for name in ("LN_zero", "EN_negative", "alpha_h_1e-9_ni_inf"):
        pix, L, ov, _ = CASES[name]
        assert len(pix) == 1 < PIXELS
        N, T, E = zip(*pix)
        gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float32)
        p = FurParams(**ov)
        lights = [Light(tuple(L), COLOR)]
        c = _case(name, convention, jnp.float32)
        np.testing.assert_allclose(np.asarray(shade(gb, p, lights)), c["out"], rtol=1e-6)
        g = _grad_jit(p, gb, lights, _weights(jnp.float32))[0]
        scale = max(abs(float(getattr(g, f))) for f in FIELDS)
        for f in FIELDS:
            np.testing.assert_allclose(
                float(getattr(g, f)), float(getattr(c["g_p"], f)), rtol=1e-5, atol=1e-6 * scale
            )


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
    g = jax.jit(jax.grad(lambda gb: shade(gb, p, lights).sum()))(with_map)
    assert _all_finite(g)


def test_zero_lights_gradients_are_zero():
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1])
    g = jax.grad(lambda p: shade(gb, p, []).sum())(FurParams().astype(jnp.float64))
    assert all(float(getattr(g, n)) == 0 for n in FIELDS)


@functools.cache
def _grad_fu(drying):
    return jax.jit(
        jax.grad(
            lambda f, q, gb, lights: shade(gb, q, lights, fu=f, drying=drying).sum(),
            argnums=(0, 1),
        )
    )


# --extensive only (a WetDry program of its own, the suite's time): the default suite checks
# the derivative in fu through the hand adjoint (test_adjoint.py: finite differences in fu,
# and JAX's reverse mode on every stiff case), and the drying map's values in
# test_wetness.py and the GLSL parity
@pytest.mark.extensive
@pytest.mark.parametrize("fu", [0.0, 1.0])
@pytest.mark.parametrize("drying", [False, True])
def test_gradient_in_fu_at_the_ends(sphere32, fu, drying):
    gb, lights = sphere32
    g = _grad_fu(drying)(jnp.float32(fu), WetDry.default(), gb, lights)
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
_property_inputs = dict(
    N=axis_or_random,
    T=axis_or_random,
    E=axis_or_random,
    L=axis_or_random.filter(lambda v: np.linalg.norm(v) > 1e-3),
    Ks=st.sampled_from([0.0, 0.15, 1.0]),
    p=st.sampled_from([1e-3, 1.0, 10.0, 1e4]),
    ni=st.sampled_from([1.0, 10.0, 1e6, math.inf]),
    D=st.sampled_from([1e-6, 5.0, 1e4]),
)


def _finite_and_energy_bounded(N, T, E, L, Ks, p, ni, D):
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float32)
    params = FurParams(Ks=Ks, p=p, ni=ni, D=D)
    lights = [Light(L, COLOR)]
    out = np.asarray(shade(gb, params, lights))
    assert np.isfinite(out).all() and (out >= 0).all()
    assert (out <= _energy_bound(params, lights)[:, None, None] * (1 + 1e-5)).all()
    g = _grad_jit(params, gb, lights, _weights(jnp.float32))
    assert _all_finite(g)


# 10 examples in the default suite (its time limit; the stiff cases above are the
# default suite's exhaustive check), 1000 in the --extensive variant below
test_property_finite_and_energy_bounded = settings(
    max_examples=min(settings.default.max_examples, 10)
)(given(**_property_inputs)(_finite_and_energy_bounded))
test_property_finite_and_energy_bounded_many = pytest.mark.extensive(
    settings(max_examples=1000)(given(**_property_inputs)(_finite_and_energy_bounded))
)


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


class _Programs:
    """``check_grads`` of ``F(*args)`` w.r.t. one argument at a time, through three programs
    compiled once for all arguments: ``F``, its JVP and its VJP in every argument (the
    other arguments get explicit zero tangents, so the JVP program is the same for each)."""

    def __init__(self, F):
        self.F = jax.jit(F)
        self.jvp = jax.jit(lambda args, tangents: jax.jvp(F, args, tangents))
        self.vjp = jax.jit(lambda args, ct: jax.vjp(F, *args)[1](ct))

    def check(self, args, i, modes=("fwd", "rev"), **tol):
        """``jax.test_util.check_grads(lambda x: F(..x at i..), (args[i],), order=1)``."""

        def at(x):
            return (*args[:i], x, *args[i + 1 :])

        def f(x):
            return self.F(*at(x))

        def f_jvp(primals, tangents):
            zeros = [jax.tree_util.tree_map(jnp.zeros_like, a) for a in args]
            zeros[i] = tangents[0]
            return self.jvp(at(primals[0]), tuple(zeros))

        def f_vjp(x):
            return f(x), lambda ct: (self.vjp(at(x), ct)[i],)

        if "fwd" in modes:
            check_jvp(f, f_jvp, (args[i],), err_msg=f"JVP in argument {i}", **tol)
        if "rev" in modes:
            check_vjp(f, f_vjp, (args[i],), err_msg=f"VJP in argument {i}", **tol)


# JAX's own derivatives of its operations against central differences: --extensive only
# (three float64 programs of their own; the suite's time). The default suite checks the
# parameters' derivatives through the hand adjoint (test_adjoint.py: finite differences in
# every field, and JAX's reverse mode), and that the derivatives in the vectors are finite
# on every stiff case (test_values_and_gradients_finite_and_bounded above).
@pytest.mark.extensive
@pytest.mark.parametrize("which", [0, (1, 2, 3)], ids=["params", "vectors"])
def test_check_grads_params_and_vectors(which):
    N, T, E, L = _interior_pixels(6)
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64)
    p = FurParams(wmin=-0.1, wmax=0.3).astype(jnp.float64)
    lights = [Light(tuple(L), COLOR)]
    w = _weights(jnp.float64)

    def F(q, normal, tangent, view):
        g = eqx.tree_at(lambda g: (g.normal, g.tangent, g.view), gb, (normal, tangent, view))
        return _loss(q, g, lights, w)

    programs = _Programs(F)
    args = (p, gb.normal, gb.tangent, gb.view)
    for i in (which,) if which == 0 else which:  # the parameters, or each G-buffer vector
        programs.check(args, i, atol=1e-6, rtol=1e-6, eps=1e-6)


# In the default suite the derivatives in fu and at ni = inf are checked through the hand
# adjoint (test_adjoint.py: finite differences in every field and fu; the adjoint equals
# JAX's reverse mode on every stiff case, the Poisson limit included).
@pytest.mark.extensive
def test_check_grads_wetdry_fu_and_ni_inf():
    N, T, E, L = _interior_pixels(4, seed=1)
    gb = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64)
    lights = [Light(tuple(L), COLOR)]
    wd = WetDry.default().astype(jnp.float64)
    fu = jnp.float64(0.4)
    plain = _Programs(lambda fu: shade(gb, wd, lights, fu=fu).sum())
    plain.check((fu,), 0, eps=1e-6)
    p = FurParams(ni=math.inf).astype(jnp.float64)
    _Programs(lambda q: _loss(q, gb, lights, _weights(jnp.float64))).check(
        (p,), 0, modes=("rev",), atol=1e-6, rtol=1e-6, eps=1e-6
    )
    # through a wetness map (local wetness strictly inside (0, 1), away from Table 3.1's kinks)
    wet = pixel_gbuffer(N, T, E, albedo=ALBEDO, dtype=jnp.float64, wetness=[0.0, 0.1, 0.2, 0.3])
    # (w.r.t. fu: perturbing a WetDry's tied fields independently would leave the model)
    mapped = _Programs(lambda fu: shade(wet, wd, lights, fu=fu).sum())
    mapped.check((fu,), 0, eps=1e-6)
    one = jnp.float64(1.0)
    (wet_dry,), (plain_dry,) = mapped.vjp((fu,), one), plain.vjp((fu,), one)
    assert float(wet_dry) != float(plain_dry)  # the map changes the derivative
