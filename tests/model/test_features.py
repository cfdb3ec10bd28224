"""The compiled program leaves out what a scene does not need, and computes the same image."""

import collections
import math

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur import Features, FurParams, WetDry, shade
from jaxfur.model._shading import _shade


def _ops(gb, params, lights, fu, features):
    dt = gb.dtype
    dirs = (
        jnp.stack([jnp.asarray(l.direction, dt) for l in lights])
        if lights
        else jnp.zeros((0, 3), dt)
    )
    cols = (
        jnp.stack([jnp.asarray(l.color, dt) for l in lights]) if lights else jnp.zeros((0, 3), dt)
    )
    jaxpr = jax.make_jaxpr(lambda g, p, d, c, f: _shade.__wrapped__(g, p, d, c, f, features))(
        gb, params.astype(dt), dirs, cols, jnp.asarray(fu, dt)
    )
    return collections.Counter(str(e.primitive) for e in _eqns(jaxpr.jaxpr))


def _eqns(jaxpr):
    for e in jaxpr.eqns:
        yield e
        for sub in jax.extend.core.jaxprs_in_params(e.params):
            yield from _eqns(sub)


def _dry(**kw):
    return FurParams(**kw)


CASES = {
    # tint = shift = 0: the lobe's colour (R29) and tilt (R30) are left out
    "default": (_dry(), {"tint": False, "shift": False}),
    "lobe": (_dry(tint=0.5, shift=-0.3), {"tint": True, "shift": True}),
    "poisson": (_dry(ni=math.inf), {"finite_ni": False}),
    "no_surface_shadow": (_dry(rho_surface=0.0), {"surface_shadow": False}),
    "no_specular": (_dry(Ks=0.0), {"specular": False}),
    "dalmatian": (jaxfur.preset("dalmatian").dry, {"directional": False}),
    "no_hair_shadow": (_dry(s=0.0), {"hair_shadow": False}),
    "mirror": (_dry(specular="mirror"), {"convention": "mirror"}),
    "goldman": (_dry(specular="goldman"), {"convention": "goldman"}),
    "everything_off": (
        _dry(ni=math.inf, rho_surface=0.0, Ks=0.0, s=0.0, rho_reflect=0.3, rho_transmit=0.3),
        {
            "finite_ni": False,
            "surface_shadow": False,
            "specular": False,
            "directional": False,
            "hair_shadow": False,
        },
    ),
}


@pytest.mark.parametrize("name", CASES)
def test_features_derived_and_outputs_equal_general_path(sphere32, name):
    params, expected = CASES[name]
    gb, lights = sphere32
    f = Features.of(gb, params, len(lights))
    for k, v in expected.items():
        assert getattr(f, k) == v, k
    assert f.tangent_map and f.mask and not f.local_wetness  # structure of the fixture
    special = shade(gb, params, lights, features=f)
    general = shade(gb, params, lights, features=f.general())
    np.testing.assert_allclose(np.asarray(special), np.asarray(general), rtol=2e-6, atol=1e-7)
    if name not in ("default", "lobe", "mirror", "goldman"):
        ops_s, ops_g = _ops(gb, params, lights, 0.0, f), _ops(gb, params, lights, 0.0, f.general())
        assert sum(ops_s.values()) < sum(ops_g.values())


def test_no_specular_program_has_no_power():
    """With Ks = 0 the specular power (exp(p log base)) is not traced at all."""
    gb, lights = jaxfur.analytic_scene(width=8)
    on = _ops(gb, FurParams(), lights, 0.0, Features.of(gb, FurParams(), 2))
    off = _ops(gb, FurParams(Ks=0.0), lights, 0.0, Features.of(gb, FurParams(Ks=0.0), 2))
    for prim in ("exp", "log", "log1p"):
        assert on[prim] == off[prim] + 2, prim  # one per light


def test_poisson_program_has_no_log1p():
    gb, lights = jaxfur.analytic_scene(width=8)
    p = FurParams(ni=math.inf, Ks=0.0)
    assert _ops(gb, p, lights, 0.0, Features.of(gb, p, 2))["log1p"] == 0
    q = FurParams(Ks=0.0)
    assert _ops(gb, q, lights, 0.0, Features.of(gb, q, 2))["log1p"] == 3  # E and 2 lights


def test_structure_flags():
    sc = jaxfur.analytic_scene(width=8, wetness="height")
    wd = WetDry.default()
    f = Features.of(sc.gbuffer, wd, 2, drying=True)
    assert f.wet_dry and f.local_wetness and f.drying and not f.tangent_map
    # a FurParams ignores the wetness map
    assert not Features.of(sc.gbuffer, FurParams(), 2).local_wetness
    assert Features.of(sc.gbuffer, FurParams(), 0).n_lights == 0


def test_traced_params_get_the_general_program():
    sc = jaxfur.analytic_scene(width=8)
    seen = []

    def f(ks):
        p = FurParams(Ks=ks)
        seen.append(Features.of(sc.gbuffer, p, 2))
        return shade(sc.gbuffer, p, sc.lights).sum()

    jax.make_jaxpr(jax.grad(f))(jnp.asarray(0.0, jnp.float32))  # traced: what Features sees
    assert seen[0].specular  # Ks = 0 numerically, but traced: keep the term (its gradient is not 0)


@pytest.mark.parametrize("drying", [False, True])
def test_wetness_map_and_drying_equal_general(sphere32, drying):
    gb, lights = sphere32
    wd = jaxfur.preset("tiger")
    f = Features.of(gb, wd, 2, drying=drying)
    a = shade(gb, wd, lights, fu=0.6, drying=drying, features=f)
    b = shade(gb, wd, lights, fu=0.6, drying=drying, features=f.general())
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-6, atol=1e-7)


def test_features_n_lights_must_match(sphere32):
    gb, lights = sphere32
    with pytest.raises(ValueError, match="n_lights"):
        shade(gb, FurParams(), lights, features=Features(n_lights=3))
