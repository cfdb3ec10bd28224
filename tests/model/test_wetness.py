import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reference import local_fu

from jaxfur import local_wetness, wetness_level


@pytest.mark.parametrize(
    "m,w", [(0, 1.0), (100, 0.75), (150, 0.5), (200, 0.25), (255, 0.0), (50, 0.875), (175, 0.375)]
)
def test_table_3_1(m, w):
    assert float(wetness_level(jnp.asarray(m / 255))) == pytest.approx(w)


@pytest.mark.parametrize(
    "fu,m255,expect",
    [
        (0.0, 0, 0.0),
        (0.3, 0, 0.3),
        (1.0, 0, 1.0),  # black follows fu
        (0.5, 150, 0.0),
        (0.75, 150, 0.5),
        (1.0, 150, 1.0),  # onset 0.5
        (0.25, 100, 0.0),
        (0.625, 100, 0.5),  # onset 0.25: 1 - 0.375 / 0.75
        (0.99, 255, 0.0),
        (1.0, 255, 1.0),  # white: wet only at fu = 1
    ],
)
def test_local_wetness_hand_values(fu, m255, expect):
    out = local_wetness(jnp.asarray(fu), jnp.asarray(m255 / 255))
    assert float(out) == pytest.approx(expect, abs=1e-12)


@given(fu=st.floats(0, 1), m=st.floats(0, 1))
def test_matches_reference_and_bounds(fu, m):
    out = float(local_wetness(jnp.asarray(fu), jnp.asarray(m)))
    assert 0.0 <= out <= 1.0
    assert out == pytest.approx(local_fu(fu, m), abs=1e-9)
    assert out <= fu + 1e-12  # no region is wetter than the global wetness


@given(fu=st.floats(0, 1), m=st.floats(0, 1))
def test_drying_is_wetting_of_the_inverted_map_run_backwards(fu, m):
    """SPEC 5.2: dry_local(d) uses the drying map like the wetness map uses fu."""
    d = 1 - fu
    dry_local = 1 - float(local_wetness(jnp.asarray(fu), drying_map=jnp.asarray(m), drying=True))
    assert dry_local == pytest.approx(local_fu(d, m), abs=1e-9)
    # without an explicit drying map, the inverted wetness map is used
    a = float(local_wetness(jnp.asarray(fu), wetness_map=jnp.asarray(1 - m), drying=True))
    assert a == pytest.approx(1 - dry_local, abs=1e-12)


def test_no_map_is_uniform():
    assert float(local_wetness(jnp.asarray(0.4))) == pytest.approx(0.4)
    assert float(local_wetness(jnp.asarray(0.4), drying=True)) == pytest.approx(0.4)


def test_gradient_finite_at_white_and_fu_one():
    g = jax.grad(lambda fu: local_wetness(fu, jnp.asarray(1.0)))(jnp.asarray(1.0))
    assert np.isfinite(float(g))
