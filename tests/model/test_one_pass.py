"""Forward shade at one evaluation of the per-pixel tree (model/_one_pass.py, issue 10 item 3).

The promise: the same values as the channel-first kernel (``_radiance_impl`` with
``channels_first=True``, the kernel shade used before) to 1e-6 in float32 and 1e-12 in
float64; inside a user's jit / vmap / grad; and the compiled program evaluates the
transcendentals of the tree once a pixel, not once a colour channel.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import shade_pixel

import jaxfur
from jaxfur import Features, FurParams, Light, shade
from jaxfur.model._shading import _radiance_impl

PROMISE = {jnp.float32: 1e-6, jnp.float64: 1e-12}
# Regression bounds beside the promise: measured 6.0e-8 (float32), 1.1e-16 (float64).
REGRESSION = {jnp.float32: 3e-7, jnp.float64: 2e-15}


def _channel_first(gb, params, lights, fu, drying=False):
    """The channel-first kernel on the same inputs (masked as shade masks); traceable.
    Compiled as one program (``eqx.filter_jit``: not op by op, which is slower to run)."""
    f = Features.of(gb, params, len(lights), drying)
    fu = 0.0 if fu is None else fu
    return _channel_first_jit(f, gb, params, tuple(lights), fu)


@eqx.filter_jit
def _channel_first_jit(f, gb, params, lights, fu):
    dt = gb.dtype
    dirs = jnp.stack([jnp.asarray(l.direction, dt) for l in lights])
    cols = jnp.stack([jnp.asarray(l.color, dt) for l in lights])
    fu = jnp.asarray(fu, dt)
    unmasked = eqx.tree_at(lambda g: g.mask, gb, None, is_leaf=lambda x: x is None)
    out = _radiance_impl(f, unmasked, params.astype(dt), dirs, cols, fu, channels_first=True)
    return jnp.where(gb.mask, out, 0) if f.mask else out


def _check(a, b, dt):
    err = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)).max()
    assert err <= PROMISE[dt], f"{err:.3g} over the promise {PROMISE[dt]:g}"
    assert err <= REGRESSION[dt], f"{err:.3g}: within the promise, over the regression bound"


LIGHTS3 = (
    Light((0.3, 0.8, 0.6)),
    Light((-0.6, 0.2, 0.7), (0.9, 0.7, 0.5)),
    Light((0.0, -0.3, 1.0), (0.2, 0.4, 1.0)),
)


_KERNEL_CASES = [
    (FurParams(), None, False, 2),
    (jaxfur.preset("tiger"), 0.4, False, 1),
    (jaxfur.preset("dalmatian"), 0.7, True, 3),
    (jaxfur.preset("black_dachshund"), 1.0, False, 3),
]


@pytest.mark.parametrize(
    ("params", "fu", "drying", "n", "dt"),
    # every case in float64 (the algebra); float32 (the rounding bound) for the default
    # and the drying dalmatian, the others with --extensive (their own compiled programs)
    [pytest.param(*c, jnp.float64) for c in _KERNEL_CASES]
    + [pytest.param(*c, jnp.float32) for c in (_KERNEL_CASES[0], _KERNEL_CASES[2])]
    + [
        pytest.param(*c, jnp.float32, marks=pytest.mark.extensive)
        for c in (_KERNEL_CASES[1], _KERNEL_CASES[3])
    ],
)
def test_matches_the_channel_first_kernel(sphere32, dt, params, fu, drying, n):
    """With the sphere's wetness and tangent maps, wetting and drying, 1 to 3 lights."""
    gb, lights = sphere32
    gb = gb.astype(dt)
    lights = (LIGHTS3 if n == 3 else tuple(lights))[:n]
    a = shade(gb, params.astype(dt), lights, fu=fu, drying=drying)
    assert a.dtype == dt
    _check(a, _channel_first(gb, params, lights, fu, drying), dt)


def test_general_path_and_no_lights(sphere32):
    gb, lights = sphere32
    p = jaxfur.preset("tiger")
    feats = Features.of(gb, p, len(lights)).general()
    a = shade(gb, p, lights, fu=0.3, features=feats)
    ref = _channel_first(gb, p, lights, 0.3)
    _check(a, ref, jnp.float32)
    assert not np.asarray(shade(gb, p, (), fu=0.3)).any()


# float32: a program of its own; float32 with a skin colour is in the GLSL parity tests
@pytest.mark.parametrize(
    "dt", [pytest.param(jnp.float32, marks=pytest.mark.extensive), jnp.float64]
)
def test_separate_skin_colour(sphere32, dt):
    """With a skin plane the tail keeps three planes a light (a, b, c)."""
    gb, lights = sphere32
    skin = jnp.roll(gb.albedo, 5, axis=2) * 0.5 + 0.1
    gb = eqx.tree_at(lambda g: g.skin, gb, skin, is_leaf=lambda x: x is None).astype(dt)
    p = jaxfur.preset("tiger")
    assert Features.of(gb, p, len(lights)).skin
    _check(shade(gb, p.astype(dt), lights, fu=0.5), _channel_first(gb, p, lights, 0.5), dt)


def test_one_pixel_against_the_float64_reference():
    """Independently of both kernels: tests/reference.py's float64 model of one pixel."""
    from conftest import pixel_gbuffer

    N, T, E = (0.1, 0.2, 1.0), (1.0, 0.3, -0.1), (0.2, 0.1, 1.0)
    gb = pixel_gbuffer(N, T, E)
    p = FurParams()
    ls = [Light((0.4, 0.5, 0.8), (1.0, 0.9, 0.8)), Light((-0.3, 0.1, 0.9))]
    a = np.asarray(shade(gb, p, ls))[:, 0, 0]
    pd = {k: float(getattr(p, k)) for k in jaxfur.FIELDS}
    ref = shade_pixel(
        list(N), list(T), list(E), [0.5, 0.3, 0.2], pd,
        [(np.asarray(l.direction, float), np.asarray(l.color, float)) for l in ls],
    )  # fmt: skip
    np.testing.assert_allclose(a, ref, rtol=1e-12, atol=1e-13)


# its own compiled programs (jit of vmap, and of vmap of grad); the default suite checks
# shade inside a user's jit and vmap (test_shading.py) and the derivative layout against
# the value's (test_shading.py: test_value_and_derivative_layouts_agree)
@pytest.mark.extensive
def test_inside_user_jit_vmap_and_grad(sphere32):
    gb, lights = sphere32
    wd = jaxfur.preset("tiger")
    fus = jnp.asarray([0.0, 0.35, 0.9], jnp.float32)
    batched = jax.jit(jax.vmap(lambda fu: shade(gb, wd, lights, fu=fu)))(fus)
    for i, fu in enumerate(np.asarray(fus)):
        _check(batched[i], _channel_first(gb, wd, lights, float(fu)), jnp.float32)

    # grad through jit and vmap: the same as the channel-first kernel's own derivative
    def loss(kd, fu, kernel):
        p = eqx.tree_at(lambda w: w.dry.Kd, wd, kd)
        return jnp.sum(kernel(p, fu) ** 2)

    ours = lambda p, fu: shade(gb, p, lights, fu=fu)  # noqa: E731
    theirs = lambda p, fu: jnp.asarray(_channel_first(gb, p, lights, fu))  # noqa: E731
    g1 = jax.jit(jax.vmap(jax.grad(lambda k, fu: loss(k, fu, ours)), (None, 0)))(0.5, fus)
    g2 = jax.vmap(jax.grad(lambda k, fu: loss(k, fu, theirs)), (None, 0))(0.5, fus)
    np.testing.assert_allclose(np.asarray(g1), np.asarray(g2), rtol=2e-5)
    assert np.all(np.isfinite(np.asarray(g1))) and np.all(np.asarray(g1) != 0)


def test_the_tree_is_evaluated_once_a_pixel(sphere32):
    """XLA's cost analysis of the compiled programs: the channel-first kernel evaluates each
    transcendental once a colour channel, shade once a pixel (a third)."""
    gb, lights = sphere32
    p = FurParams()

    def per_pixel(fn):
        c = jax.jit(fn).lower(gb, p).compile().cost_analysis()
        c = c[0] if isinstance(c, list) else c
        return c["transcendentals"] / (gb.shape[0] * gb.shape[1])

    ours = per_pixel(lambda g, q: shade(g, q, lights))
    theirs = per_pixel(lambda g, q: _channel_first(g, q, lights, 0.0))
    assert theirs > 0
    assert ours == pytest.approx(theirs / 3, rel=0.05)
