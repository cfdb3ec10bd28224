"""The GLSL twin against the JAX model, pixel for pixel (float32 both)."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import pixel_gbuffer
from stability_cases import CASES, PAD_PIXEL, PIXELS

import jaxfur
from jaxfur import FurParams, Light, WetDry
from jaxfur.gl import gl_context, shade_gl
from jaxfur.gl._program import fragment_source

BOUND = 1e-4  # the contract: max abs error on covered pixels (values are O(1))
# A regression bound beside it: the largest error measured over this file is 1.8e-7 (20
# lights; presets with maps <= 1.1e-7, llvmpipe), so 2e-6 catches a change of the math.
REGRESSION = 2e-6


def check(err: float) -> None:
    assert err <= BOUND, f"{err:.3g} breaks the parity contract {BOUND:g}"
    assert err <= REGRESSION, f"{err:.3g} is within the contract but over the regression bound"


def _parity(gb, params, lights, **kw):
    a = np.asarray(jaxfur.shade(gb, params, lights, **kw), np.float64)
    b = shade_gl(gb, params, lights, **kw).astype(np.float64)
    assert b.shape == a.shape and np.isfinite(b).all()
    m = np.asarray(gb.mask) if gb.mask is not None else np.ones(gb.shape, bool)
    return np.abs(a - b)[:, m].max()


def test_context_is_a_real_gl_context():
    ctx = gl_context()
    assert ctx.version_code >= 330
    assert gl_context() is ctx  # one context per process


@pytest.fixture(scope="module")
def sphere32_drying(sphere32):
    """The sphere with a wetness map, a tangent map and a (random) drying map."""
    gb, lights = sphere32
    rng = np.random.default_rng(1)
    dry = jnp.asarray(rng.uniform(0, 1, gb.shape), jnp.float32)
    return eqx.tree_at(lambda g: g.drying, gb, dry, is_leaf=lambda x: x is None), lights


# fu = 0.5 for every preset: tests/render/test_render.py (the dog, both GL paths' G-buffer)
@pytest.mark.parametrize("fu", [0.0, pytest.param(0.5, marks=pytest.mark.extensive), 1.0])
@pytest.mark.parametrize("name", list(jaxfur.PRESETS))
def test_presets_at_wetness_levels(sphere32, sphere32_drying, name, fu):
    """Every preset at fu 0, 0.5, 1 with the maps: wetting (wetness map), drying with the
    default (inverted) drying map, and drying with a drying map of its own."""
    gb, lights = sphere32
    check(_parity(gb, jaxfur.preset(name), lights, fu=fu))
    check(_parity(gb, jaxfur.preset(name), lights, fu=fu, drying=True))
    gbd, _ = sphere32_drying
    check(_parity(gbd, jaxfur.preset(name), lights, fu=fu, drying=True))


@pytest.mark.parametrize("drying", [False, True])
def test_wetness_and_drying_maps(drying):
    # 24 px: the size of sphere32, whose presets' programs these are (the same terms)
    gb, lights = jaxfur.analytic_scene("patch", 24, wetness="height", tangent_map=True)
    check(_parity(gb, WetDry.default(), lights, fu=0.6, drying=drying))


def test_a_second_lobe_that_varies_with_wetness():
    """R33: the second lobe's Ks2 and p2 interpolated per pixel by the wetness map, off dry
    and on wet, with its facet factor's exponent from 0 dry to 12 wet (R34): the GLSL
    twin's wet fields (the generated WET_FIELDS) against JAX. (Without the facet factor:
    test_extreme_parameters_on_the_sphere's second lobe.)"""
    gb, lights = jaxfur.analytic_scene("patch", 24, wetness="height", tangent_map=True)
    base = WetDry.default()
    wd = WetDry(base.dry.replace(Ks2=0.0, p2=20.0), base.wet.replace(Ks2=0.8, p2=60.0, q2=12.0))
    check(_parity(gb, wd, lights, fu=0.6))
    # the lobe and its factor are in the image (the parity is not that of images without)
    lobe = np.asarray(jaxfur.shade(gb, wd, lights, fu=0.6))
    plain = np.asarray(jaxfur.shade(gb, base, lights, fu=0.6))
    no_facet = WetDry(wd.dry, wd.wet.replace(q2=0.0))
    assert np.abs(lobe - plain).max() > 1e-2
    assert np.abs(lobe - np.asarray(jaxfur.shade(gb, no_facet, lights, fu=0.6))).max() > 1e-2


def test_explicit_drying_map_and_skin():
    gb, lights = jaxfur.analytic_scene("sphere", 32, wetness="height")
    rng = np.random.default_rng(1)
    gb = jaxfur.GBuffer(
        gb.normal,
        gb.tangent,
        gb.view,
        gb.albedo,
        gb.mask,
        gb.wetness,
        skin=jnp.asarray(rng.uniform(0, 1, (3, 32, 32)), jnp.float32),
        drying=jnp.asarray(rng.uniform(0, 1, (32, 32)), jnp.float32),
    )
    check(_parity(gb, WetDry.default(), lights, fu=0.3, drying=True))


@pytest.mark.parametrize(
    "params",
    [
        FurParams(specular="goldman"),
        FurParams(ni=math.inf),
        FurParams(Ks=0.0, Kd=0.0),
        FurParams(rho_surface=0.0, s=0.0),
        FurParams(p=1e4),
        FurParams(p=1e-3),
        FurParams(D=1e3, ni=1.0),
        FurParams(D=1e-6, ni=1e6),
        FurParams(wmin=0.2, wmax=0.2),
        # the second, white lobe (R32) of the unshifted tangent beside a shifted first one
        FurParams(tint=0.7, shift=-0.4, Ks=0.8, p=40.0, Ks2=0.5, p2=60.0),
        # ... with a sharp facet factor (R34), and the first lobe's back-scattering (R35)
        FurParams(Ks2=0.5, p2=60.0, q2=40.0, qK=3.0, rho_transmit=1.0),
        # the surface shadow shifted with the view (R36), a step and a ramp past N.L = 0
        FurParams(wview=0.7, wmin=-0.2, wmax=0.6, rho_surface=0.9),
    ],
    ids=[
        "goldman",
        "ni_inf",
        "Ks_Kd_0",
        "no_shadows",
        "p_1e4",
        "p_1e-3",
        "alpha_ge_1",
        "alpha_tiny",
        "wmin_eq_wmax",
        "tint_shift_and_second_lobe",
        "second_lobe_facet",
        "view_terminator",
    ],
)
def test_extreme_parameters_on_the_sphere(sphere32, params):
    gb, lights = sphere32
    check(_parity(gb, params, lights))


# Cases of the stability suite that sit on a discontinuity of the model itself (float32
# rounding decides the side, in either backend): excluded from the parity bound.
_DISCONTINUOUS = {"p_1e-3_base_rounds_to_zero"}


@pytest.mark.parametrize("name", [n for n in CASES if n not in _DISCONTINUOUS])
def test_stiff_cases(name):
    """Each case padded to PIXELS pixels with the benign PAD_PIXEL (as in test_stability.py):
    the cases of the same terms share one compiled program; the pad is compared too."""
    pix, L, ov, _ = CASES[name]
    N, T, E = zip(*(list(pix) + [PAD_PIXEL] * (PIXELS - len(pix))))
    gb = pixel_gbuffer(N, T, E, dtype=jnp.float32)
    check(_parity(gb, FurParams(**ov), [Light(tuple(L), (1.0, 0.9, 0.7))]))


@pytest.mark.parametrize("n", [0, 1, 20])
def test_any_number_of_lights(n):
    rng = np.random.default_rng(n)
    gb, _ = jaxfur.analytic_scene("sphere", 24)
    lights = [Light(tuple(rng.normal(size=3)), tuple(rng.uniform(0, 1, 3))) for _ in range(n)]
    check(_parity(gb, FurParams(), lights))


def test_defines_leave_out_unused_terms():
    gb, lights = jaxfur.analytic_scene("sphere", 8)
    lean = jaxfur.Features.of(gb, jaxfur.preset("dalmatian").dry.replace(ni=math.inf, Ks=0.0), 2)
    src = fragment_source(lean)
    for flag in ("SPECULAR", "TINT", "SHIFT", "DIRECTIONAL", "FINITE_NI", "WET_DRY", "TANGENT_MAP"):
        assert f"#define {flag}\n" not in src
    assert "#define SURFACE_SHADOW\n" in src and "#define N_LIGHTS 2\n" in src


def test_per_pixel_parameters_are_refused():
    gb, lights = jaxfur.analytic_scene("sphere", 8)
    with pytest.raises(ValueError, match="uniform parameters"):
        shade_gl(gb, FurParams(Ks=np.full((8, 8), 0.2)), lights)
