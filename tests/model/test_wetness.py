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
def test_drying_reads_the_drying_map_like_a_wetness_map(fu, m):
    """SPEC 5.2 rev. 2: while drying, the drying map is read exactly like a wetness map."""
    out = float(local_wetness(jnp.asarray(fu), drying_map=jnp.asarray(m), drying=True))
    assert out == pytest.approx(local_fu(fu, m), abs=1e-9)
    # without an explicit drying map, the inverted wetness map is the drying map
    a = float(local_wetness(jnp.asarray(fu), wetness_map=jnp.asarray(1 - m), drying=True))
    assert a == pytest.approx(out, abs=1e-12)
    # an explicit drying map wins over the wetness map
    b = local_wetness(jnp.asarray(fu), jnp.asarray(0.3), jnp.asarray(m), drying=True)
    assert float(b) == pytest.approx(out, abs=1e-12)


@pytest.mark.parametrize(
    "fu,d255,expect",
    [
        # by hand from SPEC 5.2: fu_local = clamp(1 - (1 - fu) / w(d), 0, 1), d the drying map
        (0.9, 255, 0.0),  # white in the drying map (wet first): dry as soon as fu < 1
        (1.0, 255, 1.0),
        (0.9, 0, 0.9),  # black: follows fu, the last to dry
        (0.2, 0, 0.2),
        (0.75, 150, 0.5),  # w = 0.5: 1 - 0.25 / 0.5
        (0.5, 150, 0.0),
        (0.8, 100, 1 - 0.2 / 0.75),  # w = 0.75
        (0.8, 175, 1 - 0.2 / 0.375),  # w = 0.375 (between the 150 and 200 rows)
    ],
)
def test_drying_hand_values(fu, d255, expect):
    out = local_wetness(jnp.asarray(fu), drying_map=jnp.asarray(d255 / 255), drying=True)
    assert float(out) == pytest.approx(expect, abs=1e-12)
    # the default drying map: the inverted wetness map
    inv = local_wetness(jnp.asarray(fu), wetness_map=jnp.asarray(1 - d255 / 255), drying=True)
    assert float(inv) == pytest.approx(expect, abs=1e-12)


def test_regions_wet_first_dry_first():
    """With the default drying map, a region dark in the wetness map (wet first) is dry
    before a light one (wet last) as fu falls, and the light one is the last to dry."""
    dark, light = jnp.asarray(20 / 255), jnp.asarray(220 / 255)
    for fu in (0.95, 0.7, 0.4):
        wet_dark = float(local_wetness(jnp.asarray(fu), dark, drying=True))
        wet_light = float(local_wetness(jnp.asarray(fu), light, drying=True))
        assert wet_dark < wet_light
        # wetting, the other way round
        assert float(local_wetness(jnp.asarray(fu), dark)) > float(
            local_wetness(jnp.asarray(fu), light)
        )


def test_no_map_is_uniform():
    assert float(local_wetness(jnp.asarray(0.4))) == pytest.approx(0.4)
    assert float(local_wetness(jnp.asarray(0.4), drying=True)) == pytest.approx(0.4)


def test_gradient_finite_at_white_and_fu_one():
    g = jax.grad(lambda fu: local_wetness(fu, jnp.asarray(1.0)))(jnp.asarray(1.0))
    assert np.isfinite(float(g))
