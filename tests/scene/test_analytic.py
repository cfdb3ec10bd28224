import inspect

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur import analytic_scene


def test_sphere_geometry():
    gb, lights = analytic_scene("sphere", 64, dtype=jnp.float64)
    N, E, T, m = (np.asarray(x) for x in (gb.normal, gb.view, gb.tangent, gb.mask))
    np.testing.assert_allclose(np.linalg.norm(N, axis=0), 1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(T, axis=0), 1, atol=1e-12)
    # covered fraction: the unit sphere seen from distance 4 with a 30 deg field of view
    r = np.tan(np.arcsin(1 / 4)) / np.tan(np.radians(15))  # silhouette radius in NDC
    assert m.mean() == pytest.approx(np.pi * r**2 / 4, rel=0.03)
    # centre pixel looks straight at the sphere: N = E = +z
    c = 32
    assert N[2, c, c] > 0.999 and E[2, c, c] > 0.999
    # front-facing everywhere it is covered; tangent lifted by 0.15 off the tangent plane
    assert ((N * E).sum(0)[m] > 0).all()
    lift = (N * T).sum(0)[m]
    np.testing.assert_allclose(lift, 0.15 / np.sqrt(1 + 0.15**2), atol=1e-9)
    assert len(lights) == 2


def test_patch_and_wetness_map():
    gb, _ = analytic_scene("patch", 32, wetness="height", dtype=jnp.float64)
    N, m, w = np.asarray(gb.normal), np.asarray(gb.mask), np.asarray(gb.wetness)
    assert m.any() and (N[2] == 1).all()
    assert 0 <= w.min() and w.max() <= 1
    # the top of the image (far edge, larger y) is darker in the wetness map: wets first
    rows = np.where(m.any(1))[0]
    assert w[rows[0]][m[rows[0]]].mean() < w[rows[-1]][m[rows[-1]]].mean()


def test_tangent_map_is_8bit():
    gb, _ = analytic_scene("sphere", 16, tangent_map=True, dtype=jnp.float64)
    v = np.asarray(gb.tangent_map) * 255
    np.testing.assert_allclose(v, np.round(v), atol=1e-9)


@pytest.mark.parametrize(
    "kw", [dict(shape="cube"), dict(width=0), dict(wetness="rain"), dict(fov_y=190.0)]
)
def test_bad_arguments(kw):
    with pytest.raises(ValueError):
        inspect.unwrap(analytic_scene)(**kw)  # past the test-time type-check hook


def test_shard_rows_single_device_is_identity():
    gb, lights = analytic_scene("sphere", 8)
    a = jaxfur.shade(gb, jaxfur.FurParams(), lights)
    b = jaxfur.shade(jaxfur.shard_rows(gb), jaxfur.FurParams(), lights)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
