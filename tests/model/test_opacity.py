import inspect
import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxfur
from jaxfur import FurParams, alpha_f, opacity


def _exact(sin, VN, DA, ni):
    """1 - (1 - alpha_h)^ni in float64 via log1p/expm1 (the exact value)."""
    if VN <= 0:
        return 1.0
    a = DA * sin / VN / ni
    if a >= 1:
        return 1.0
    return -math.expm1(ni * math.log1p(-a))


@pytest.mark.parametrize("alpha_h", [1e-9, 1e-7, 1e-5, 1e-3, 0.1, 0.9])
@pytest.mark.parametrize("ni", [1.0, 10.0, 1e3, 1e6])
def test_float32_keeps_relative_precision_for_tiny_alpha_h(alpha_h, ni):
    """SPEC 2: the naive power is exactly 0 in float32 below alpha_h ~ 6e-8; the library's
    form keeps relative precision (bound: 1e-6 relative)."""
    DA = alpha_h * ni  # with sin = VN = 1
    f32 = jnp.float32
    out = float(
        alpha_f(jnp.ones((), f32), jnp.ones((), f32), jnp.asarray(DA, f32), jnp.asarray(ni, f32))
    )
    exact = _exact(1.0, 1.0, float(np.float32(DA)), float(np.float32(ni)))
    assert out == pytest.approx(exact, rel=1e-6)


def test_poisson_limit():
    """ni = inf is 1 - exp(-D A_h g) (SPEC 2), both in the general and specialised form."""
    c = 0.37
    for finite_ni in (True, False):
        out = alpha_f(
            jnp.asarray(1.0),
            jnp.asarray(1.0),
            jnp.asarray(c),
            jnp.asarray(math.inf),
            finite_ni=finite_ni,
        )
        assert float(out) == pytest.approx(1 - math.exp(-c), rel=1e-14)
    # large finite ni converges to the limit
    out = alpha_f(jnp.asarray(1.0), jnp.asarray(1.0), jnp.asarray(c), jnp.asarray(1e12))
    assert float(out) == pytest.approx(1 - math.exp(-c), rel=1e-10)


def test_grazing_and_below_surface_are_opaque():
    for VN in (0.0, -1e-8, -0.5):
        assert (
            float(alpha_f(jnp.asarray(0.5), jnp.asarray(VN), jnp.asarray(0.27), jnp.asarray(10.0)))
            == 1.0
        )


def test_alpha_h_clamped_at_one():
    # alpha_h = 2 -> clamped to 1 -> alpha_f = 1 (3.13)
    assert (
        float(alpha_f(jnp.asarray(1.0), jnp.asarray(0.1), jnp.asarray(2.0), jnp.asarray(1.0)))
        == 1.0
    )


def test_hand_value_of_public_opacity():
    """V at 60 deg from N in the plane of T: sin(V,T) = cos(60 deg) with T = x... by hand:
    N = z, T = x, V = (sin 60, 0, cos 60): sin(V, T) = |V x T| = cos 60 = 0.5, V.N = 0.5
    -> g = 1; A_h = 2.4 (0.30 + 0.15) / 2 = 0.54, alpha_h = D A_h / ni = 5 * 0.54 / 10 = 0.27
    (SPEC revision 2: rb 0.30, rt 0.15)."""
    th = math.radians(60)
    V = jnp.asarray([math.sin(th), 0, math.cos(th)]).reshape(3, 1, 1)
    T = jnp.asarray([1.0, 0, 0]).reshape(3, 1, 1)
    N = jnp.asarray([0, 0, 1.0]).reshape(3, 1, 1)
    out = opacity(V, T, N, FurParams().astype(jnp.float64))
    assert out.shape == (1, 1)
    assert float(out[0, 0]) == pytest.approx(1 - 0.73**10, rel=1e-12)


angles = st.floats(0.01, 1.5)


@given(th=angles, D=st.floats(0.0, 50), l=st.floats(0.5, 10), ni=st.floats(1, 1e4))
def test_bounded_and_monotone_in_density_and_length(th, D, l, ni):
    V = jnp.asarray([math.sin(th), 0, math.cos(th)]).reshape(3, 1, 1)
    T = jnp.asarray([0.3, 1.0, 0.2]).reshape(3, 1, 1)
    N = jnp.asarray([0, 0, 1.0]).reshape(3, 1, 1)
    p = FurParams(l=l, D=D, ni=ni).astype(jnp.float64)
    a = float(opacity(V, T, N, p)[0, 0])
    assert 0.0 <= a <= 1.0
    assert float(opacity(V, T, N, p.replace(D=D * 1.5 + 0.1))[0, 0]) >= a
    assert float(opacity(V, T, N, p.replace(l=l * 1.5))[0, 0]) >= a
    # and more hairs per region (same density) approach the Poisson limit from above
    assert float(opacity(V, T, N, p.replace(ni=math.inf))[0, 0]) <= a + 1e-15


@given(th=angles)
def test_more_grazing_views_are_more_opaque(th):
    N = jnp.asarray([0, 0, 1.0]).reshape(3, 1, 1)
    T = jnp.asarray([1.0, 0, 0]).reshape(3, 1, 1)
    p = FurParams().astype(jnp.float64)

    def a(t):
        V = jnp.asarray([0, math.sin(t), math.cos(t)]).reshape(3, 1, 1)  # sin(V,T) = 1 here
        return float(opacity(V, T, N, p)[0, 0])

    assert a(min(th * 1.05, 1.55)) >= a(th)


def test_rejects_wetdry():
    z = jnp.ones((3, 1, 1))
    with pytest.raises(ValueError, match="FurParams"):
        inspect.unwrap(opacity)(z, z, z, jaxfur.WetDry.default())
