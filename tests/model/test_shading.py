import inspect
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest
from conftest import pixel_gbuffer, unit
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from reference import interpolate, local_fu, shade_pixel

import jaxfur
from jaxfur import Features, FurParams, Light, WetDry, shade

vec = st.tuples(*[st.floats(-1, 1) for _ in range(3)]).filter(lambda v: 0.2 < np.linalg.norm(v))


def _sin(a, b):
    return np.linalg.norm(np.cross(unit(a), unit(b)))


def _pdict(p: FurParams):
    return {n: float(getattr(p, n)) for n in jaxfur.FIELDS}


# -- hand computations -------------------------------------------------------------------


def test_hand_case_front_light():
    """N = z, T = x (hair lying flat), E = L = z: every quantity by hand.

    sin(T,L) = sin(T,E) = 1, T.L = T.E = 0, L.E = 1 -> K = 1, f_dir = rho_reflect = 1.
    N.L = 1 > wmax -> f_surface = 1. psi_diffuse = Kd = 1, base = 0 + 1 = 1 -> psi_spec = Ks.
    A_h = 2.4 * (0.30 + 0.15) / 2 = 0.54, alpha_h = 5 * 0.54 * 1 / 10 = 0.27,
    alpha_f = 1 - 0.73^10. lambda = aE (1 - 0.5 aL) (albedo + 0.15) + (1 - aE)^2 albedo.
    (Both lobe forms give base = 1 here: T.L = T.E = 0.)
    """
    a = 1 - 0.73**10
    alb = np.array([0.5, 0.3, 0.2])
    expect = a * (1 - 0.5 * a) * (alb + 0.15) + (1 - a) ** 2 * alb
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1], albedo=alb)
    out = shade(gb, FurParams().astype(jnp.float64), [Light((0.0, 0.0, 1.0))])
    np.testing.assert_allclose(np.asarray(out)[:, 0, 0], expect, rtol=1e-12)


@pytest.mark.parametrize(
    ("L", "E", "cos_facet"),
    [
        ((0.0, 0.6, 0.8), (0.0, 0.6, 0.8), 0.8),  # L = E: the facet faces H, 37 deg from N
        ((0.6, 0.0, 0.8), (-0.6, 0.0, 0.8), 1.0),  # mirrored along T: the facet faces out
        ((0.6, 0.8, 0.0), (-0.6, 0.8, 0.0), 0.0),  # grazing: the facet faces sideways
    ],
)
def test_hand_case_facet_factor(L, E, cos_facet):
    """R34 by hand. N = z, T = x: every case is on the mirror cone (T.L = -T.E), where
    the second lobe's base is 1, so its light is ``w_hair f_surface Ks2 ((1 + c)/2)^q2``
    a light, ``c`` the cosine of the facet ``normalize(H - (H.T) T)`` with ``N``. The
    difference of two renders, q2 = 5 and without the second lobe, is that term alone:
    ``aE (1 - s aL) Ks2 ((1 + c)/2)^5``, with alpha_f as in the front-light case (Poisson
    limit, A_h = 0.54, D = 5): ``1 - exp(-2.7 sin(T,V) / V.N)``."""
    kw = dict(ni=math.inf, rho_surface=0.0, Ks=0.0)
    base = FurParams(**kw).astype(jnp.float64)
    lobe = FurParams(**kw, Ks2=0.4, p2=30.0, q2=5.0).astype(jnp.float64)
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], list(E))
    lights = [Light(L)]
    diff = np.asarray(shade(gb, lobe, lights) - shade(gb, base, lights))[:, 0, 0]
    a_E = 1 - math.exp(-2.7 * _sin([1, 0, 0], E) / E[2]) if E[2] > 0 else 1.0
    a_L = 1 - math.exp(-2.7 * _sin([1, 0, 0], L) / L[2]) if L[2] > 0 else 1.0
    expect = a_E * (1 - 0.5 * a_L) * 0.4 * ((1 + cos_facet) / 2) ** 5
    np.testing.assert_allclose(diff, [expect] * 3, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("L", [(0.0, 0.6, 0.8), (0.0, 1.0, 0.0), (0.0, 0.6, -0.8)])
def test_hand_case_back_scattering_factor(L):
    """R35 by hand. N = E = z, T = x, L in the y-z plane: T.L = T.E = 0, so the lobe's base
    is 1 and the first lobe is ``Ks``; ``T x E = (0, -1, 0)``, ``T x L = (0, -L_z, L_y)``,
    so ``K = L_z`` (0.8, 0, -0.8: a light on the eye's side, beside it, behind the skin).
    The difference of renders with qK = 3 and without is ``w_hair f_dir Ks [((1 + K)/2)^3
    - 1]`` (f_surface 1: rho_surface 0), ``w_hair = aE (1 - s aL)`` in the Poisson limit
    (A_h = 0.54, D = 5; a light behind the skin is opaque: aL = 1)."""
    kw = dict(ni=math.inf, rho_surface=0.0)
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1])
    diff = shade(gb, FurParams(**kw, qK=3.0).astype(jnp.float64), [Light(L)])
    diff = np.asarray(diff - shade(gb, FurParams(**kw).astype(jnp.float64), [Light(L)]))
    K = L[2]
    a_E = 1 - math.exp(-2.7)
    a_L = 1 - math.exp(-2.7 / L[2]) if L[2] > 0 else 1.0
    f_dir = (1 + K) / 2 * 1.0 + (1 - K) / 2 * 0.02
    expect = a_E * (1 - 0.5 * a_L) * f_dir * 0.15 * (((1 + K) / 2) ** 3 - 1)
    np.testing.assert_allclose(diff[:, 0, 0], [expect] * 3, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    ("NL", "NE", "w"),
    [(0.8, 0.5, 0.2), (0.8, 1.0, 0.7), (-0.3, 0.2, 1.0), (0.3, -0.4, 0.5)],
    ids=["lit", "head_on", "past_the_terminator", "behind"],
)
def test_hand_case_view_terminator(NL, NE, w):
    """R36 by hand. N = z, T = x, L and E in the y-z plane (T is perpendicular to both:
    sin(T, L) = sin(T, E) = 1). With Ks = 0, s = 0, rho_reflect = rho_transmit = 1,
    rho_surface = 1, wmin = 0 and wmax = 1, the hair term is ``aE f_surface Kd albedo``
    and only f_surface changes with wview: the difference of renders with and without is
    ``aE [smoothstep(N.L + w (1 - clamp(N.E, 0, 1))) - smoothstep(N.L)]``, smoothstep(x) =
    3x² - 2x³ on [0, 1]: 0 for a head-on view (N.E = 1); past the terminator (N.L < 0) the
    hair is lit where the skin is not. A view behind the skin (N.E < 0, clamped to 0; the
    hair is opaque there, aE = 1) takes the whole shift."""
    kw = dict(ni=math.inf, Ks=0.0, s=0.0, rho_reflect=1.0, rho_transmit=1.0, Kd=1.0)
    kw.update(rho_surface=1.0, wmin=0.0, wmax=1.0)
    L, E = (0.0, math.sqrt(1 - NL**2), NL), (0.0, -math.sqrt(1 - NE**2), NE)
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], list(E), albedo=(1.0, 1.0, 1.0))
    on = shade(gb, FurParams(**kw, wview=w).astype(jnp.float64), [Light(L)])
    diff = np.asarray(on - shade(gb, FurParams(**kw).astype(jnp.float64), [Light(L)]))

    def sm(x):
        x = min(max(x, 0.0), 1.0)
        return 3 * x**2 - 2 * x**3

    a_E = 1 - math.exp(-2.7 / NE) if NE > 0 else 1.0
    expect = a_E * (sm(NL + w * (1 - min(max(NE, 0.0), 1.0))) - sm(NL))
    np.testing.assert_allclose(diff[:, 0, 0], [expect] * 3, rtol=1e-12, atol=1e-15)
    assert (expect == 0.0) == (NE == 1.0)  # the cases test something


def test_hand_case_back_light():
    """L = -E through the hair plane: K = -1, f_dir = rho_transmit; N.L = -1 < wmin ->
    f_surface = 1 - rho_surface = 0.5; L.N < 0 -> alpha_f(L) = 1 (skin unlit, hair at 1 - s)."""
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1], albedo=(1.0, 1.0, 1.0))
    p = FurParams().astype(jnp.float64)
    out = shade(gb, p, [Light((0.0, 0.0, -1.0))])
    aE = 1 - 0.73**10
    # sin(T, L) = 1, T.L = 0: base = 0 + 1 * 1 = 1 -> spec = Ks
    expect = aE * (1 - 0.5) * 0.02 * 0.5 * (1.0 + 0.15)
    np.testing.assert_allclose(np.asarray(out)[:, 0, 0], expect, rtol=1e-12)


def test_specular_conventions_peak_where_the_docs_say():
    """goldman peaks at T.E = T.L, mirror at T.E = -T.L (SPEC 1)."""
    T = unit([1, 0, 0.0])
    L = unit([0.6, 0, 0.8])
    E_same = unit([0.6, 0.0, 0.8])  # T.E = T.L
    E_mirror = unit([-0.6, 0.0, 0.8])  # T.E = -T.L
    p = FurParams(Kd=0.0, Ks=1.0, p=50.0, rho_transmit=1.0, rho_surface=0.0, D=1e3).astype(
        jnp.float64
    )
    for conv, peak, off in (("goldman", E_same, E_mirror), ("mirror", E_mirror, E_same)):
        q = p.replace(specular=conv)
        gb = pixel_gbuffer([[0, 0, 1]] * 2, [T] * 2, [peak, off])
        out = np.asarray(shade(gb, q, [Light(tuple(L))]))
        assert out[0, 0, 0] > 10 * out[0, 0, 1], conv


@pytest.mark.parametrize("specular", ["mirror", "goldman"])
@settings(max_examples=max(settings.default.max_examples // 2, 10))  # two conventions: half each
@given(N=vec, T=vec, E=vec, L=vec, data=st.data())
def test_matches_reference_float64(specular, N, T, E, L, data):
    N, T, E, L = map(unit, (N, T, E, L))
    # non-degenerate: K defined (E.N <= 0 is covered: alpha_f(E) = 1, one-sided), and the
    # facet of R34 too: a half vector (L != -E) off the tangent
    assume(_sin(T, L) >= 0.05 and _sin(T, E) >= 0.05 and abs(np.dot(E, N)) >= 0.05)
    H = np.add(L, E)
    assume(np.linalg.norm(H) >= 0.05 and _sin(T, H) >= 0.05)
    draw = lambda lo, hi: data.draw(st.floats(lo, hi))  # noqa: E731
    rb = draw(0.01, 0.5)
    p = FurParams(
        l=draw(1.0, 5.0),
        rb=rb,
        rt=rb * draw(0, 1),
        D=draw(0.5, 20),
        ni=draw(1, 100),
        Kd=draw(0, 1),
        Ks=draw(0, 1),
        p=draw(0.5, 50),
        rho_reflect=draw(0, 1),
        rho_transmit=draw(0, 1),
        rho_surface=draw(0, 1),
        wmin=-0.2,
        wmax=draw(-0.1, 0.6),
        s=draw(0, 1),
        Kdskin=draw(0, 1),
        tint=draw(0, 1),
        shift=draw(-0.6, 0.6),
        qK=draw(0, 12),  # its back-scattering factor (R35)
        wview=draw(0, 1),  # the surface shadow's shift with the view (R36)
        Ks2=draw(0, 1),  # the second, white lobe (R32)
        p2=draw(0.5, 100),
        q2=draw(0, 40),  # its facet factor (R34)
        specular=specular,
    ).astype(jnp.float64)
    alb, I = [0.6, 0.4, 0.2], [1.0, 0.8, 0.5]
    gb = pixel_gbuffer(N, T, E, albedo=alb)
    out = np.asarray(shade(gb, p, [Light(tuple(L), tuple(I))]))[:, 0, 0]
    ref = shade_pixel(N, T, E, alb, _pdict(p), [(L, I)], specular=specular)
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12)


def test_many_lights_sum_and_scan_path():
    """Radiance is additive over lights (3.19); > 16 lights take the lax.scan path."""
    rng = np.random.default_rng(0)
    gb = pixel_gbuffer([[0, 0, 1]] * 3, [[1, 0, 0.2], [0, 1, 0.1], [1, 1, 0]], [[0, 0.3, 1]] * 3)
    p = FurParams().astype(jnp.float64)
    lights = [Light(tuple(rng.normal(size=3)), tuple(rng.uniform(0, 1, 3))) for _ in range(20)]
    total = np.asarray(shade(gb, p, lights))
    parts = sum(np.asarray(shade(gb, p, [light])) for light in lights)
    np.testing.assert_allclose(total, parts, rtol=1e-12)


def test_zero_lights_give_black():
    gb = pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1])
    out = shade(gb, FurParams(), [])
    assert out.shape == (3, 1, 1) and float(jnp.abs(out).max()) == 0


def test_mask_zeroes_uncovered_pixels():
    gb = pixel_gbuffer([[0, 0, 1]] * 2, [[1, 0, 0]] * 2, [[0, 0, 1]] * 2, mask=[True, False])
    out = np.asarray(shade(gb, FurParams(), [Light((0, 0, 1.0))]))
    assert (out[:, 0, 0] > 0).all() and (out[:, 0, 1] == 0).all()


def test_separate_skin_colour():
    """With aE < 1 the skin shows through: changing the skin changes only the skin term."""
    N, T, E, L = [0, 0, 1], [1, 0, 0], [0, 0, 1], (0.0, 0.0, 1.0)
    p = FurParams().astype(jnp.float64)
    a = np.asarray(shade(pixel_gbuffer(N, T, E), p, [Light(L)]))[:, 0, 0]
    b = np.asarray(shade(pixel_gbuffer(N, T, E, skin=[0.0, 0.0, 0.0]), p, [Light(L)]))[:, 0, 0]
    aE = 1 - 0.73**10
    np.testing.assert_allclose(a - b, (1 - aE) ** 2 * np.array([0.5, 0.3, 0.2]), rtol=1e-12)


# -- wet / dry ----------------------------------------------------------------------------


@pytest.mark.parametrize("fu", [0.0, 0.4, 1.0])
def test_wetdry_without_map_equals_params_at_fu(sphere64, fu):
    gb = jaxfur.GBuffer(
        sphere64.gbuffer.normal,
        sphere64.gbuffer.tangent,
        sphere64.gbuffer.view,
        sphere64.gbuffer.albedo,
    )
    wd = WetDry.default().astype(jnp.float64)
    a = shade(gb, wd, sphere64.lights, fu=fu)
    b = shade(gb, wd.at(fu), sphere64.lights)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)


def test_wetness_map_pixels_follow_local_wetness():
    """A map pixel of value 150/255 (onset 0.5) at fu = 0.75 is at local wetness
    1 - 0.25 / 0.5 = 0.5 (SPEC 5.2); black follows fu; white stays dry until fu = 1."""
    k = 3
    N, T, E = [[0, 0, 1]] * k, [[1, 0, 0.3]] * k, [[0, 0.4, 1]] * k
    m = [150 / 255, 0.0, 1.0]
    gb = pixel_gbuffer(N, T, E, wetness=m)
    wd = WetDry.default().astype(jnp.float64)
    light = [Light((0.3, 0.2, 1.0))]
    out = np.asarray(shade(gb, wd, light, fu=0.75))
    plain = pixel_gbuffer(N, T, E)
    for i, local in enumerate([0.5, 0.75, 0.0]):
        ref = np.asarray(shade(plain, wd.at(local), light))[:, 0, i]
        np.testing.assert_allclose(out[:, 0, i], ref, rtol=1e-10)
    # drying (SPEC 5.2 rev. 2): the drying map, by default the inverted wetness map, read
    # like a wetness map. Pixel 1 (wetness map 0: wet first; drying map 1 = white) is dry
    # again first: 0 at fu = 0.75. Pixel 2 (drying map 0) follows fu. Pixel 0: drying map
    # 105/255, w = 0.75 - 0.25 * 5/50 = 0.725, local = 1 - 0.25 / 0.725.
    out_d = np.asarray(shade(gb, wd, light, fu=0.75, drying=True))
    for i, local in [(0, 1 - 0.25 / 0.725), (1, 0.0), (2, 0.75)]:
        ref = np.asarray(shade(plain, wd.at(local), light))[:, 0, i]
        np.testing.assert_allclose(out_d[:, 0, i], ref, rtol=1e-10)


@pytest.mark.parametrize("dry_ks2", [0.3, 0.0])
def test_the_second_lobe_follows_the_wetness_function(dry_ks2):
    """R33: ``Ks2`` and ``p2`` are wet fields. Three pixels of a wetness map at fu = 0.75
    (local wetness 0.5, 0.75 and 0, SPEC 5.2) against the independent float64 reference at
    those wetnesses (its own 3.20); a lobe that is off dry and on wet is still drawn."""
    k = 3
    N, T, E = [[0, 0, 1]] * k, [[1, 0, 0.3]] * k, [[0.1, 0.4, 1]] * k
    gb = pixel_gbuffer(N, T, E, wetness=[150 / 255, 0.0, 1.0])
    base = WetDry.default()
    wd = WetDry(base.dry.replace(Ks2=dry_ks2, p2=30.0), base.wet.replace(Ks2=0.7, p2=90.0)).astype(
        jnp.float64
    )
    # the light on the mirror cone of E about T (the lobe's peak): L = E - 2 (E.T) T
    Eu, Tu = np.asarray(unit(E[0])), np.asarray(unit(T[0]))
    L, I = tuple(Eu - 2 * np.dot(Eu, Tu) * Tu), (1.0, 0.9, 0.8)
    out = np.asarray(shade(gb, wd, [Light(L, I)], fu=0.75))
    alb = [0.5, 0.3, 0.2]  # pixel_gbuffer's default albedo
    for i, local in enumerate([0.5, 0.75, 0.0]):
        P = interpolate(_pdict(wd.dry), _pdict(wd.wet), local)
        ref = shade_pixel(N[i], T[i], E[i], alb, P, [(L, I)])
        np.testing.assert_allclose(out[:, 0, i], ref, rtol=1e-9, atol=1e-12)
    # the wet lobe is in the image: the same without it differs where the pixel is wet
    no_wet = WetDry(wd.dry, wd.wet.replace(Ks2=dry_ks2))
    other = np.asarray(shade(gb, no_wet, [Light(L, I)], fu=0.75))
    assert np.abs(other[:, 0, :2] - out[:, 0, :2]).max() > 1e-3


def test_wet_fur_is_darker_and_shinier_at_full_wetness(sphere64):
    """Thesis 3.2.1: diffuse falls (Kd -30 %), specular rises; in the default scene the
    summed radiance over the sphere falls."""
    wd = WetDry.default().astype(jnp.float64)
    dry = shade(sphere64.gbuffer, wd, sphere64.lights, fu=0.0)
    wet = shade(sphere64.gbuffer, wd, sphere64.lights, fu=1.0)
    assert float(wet.sum()) < float(dry.sum())


# -- argument errors -----------------------------------------------------------------------


def test_argument_errors(sphere32):
    gb, lights = sphere32
    with pytest.raises(ValueError, match="pass the global wetness"):
        shade(gb, WetDry.default(), lights)
    with pytest.raises(ValueError, match="fu applies to a WetDry"):
        shade(gb, FurParams(), lights, fu=0.5)
    with pytest.raises(ValueError, match="outside \\[0, 1\\]"):
        shade(gb, WetDry.default(), lights, fu=1.5)
    # wrong types: the test-time jaxtyping hook would catch these first; the library's own
    # message is what users without the hook see
    raw = inspect.unwrap(shade)
    with pytest.raises(ValueError, match="lights\\[0\\]"):
        raw(gb, FurParams(), [(0, 0, 1)])
    with pytest.raises(ValueError, match="FurParams or a WetDry"):
        raw(gb, {"Kd": 1}, lights)


def test_gbuffer_shape_errors():
    # Shape errors: ValueError naming the field; under the test-time jaxtyping hook the
    # named-axis check fires first, with its own message naming the field.
    z = jnp.zeros((3, 4, 5))
    shape_error = (ValueError, jaxtyping.TypeCheckError)
    with pytest.raises(shape_error, match="view"):
        jaxfur.GBuffer(z, z, jnp.zeros((3, 4, 4)), z)
    with pytest.raises(shape_error, match="normal"):
        jaxfur.GBuffer(jnp.zeros((4, 5, 3)), z, z, z)
    with pytest.raises(ValueError, match="GBuffer.wetness holds"):
        jaxfur.GBuffer(z, z, z, z, wetness=jnp.full((4, 5), 2.0))
    with pytest.raises(ValueError, match="Light.direction"):
        Light((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="Light.color"):
        Light((0.0, 0.0, 1.0), (1.0, -1.0, 0.0))


def test_shade_inside_user_jit_and_vmap(sphere32):
    gb, lights = sphere32
    wd = WetDry.default()
    direct = shade(gb, wd, lights, fu=0.3)
    jitted = jax.jit(lambda fu: shade(gb, wd, lights, fu=fu))(0.3)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(direct), rtol=2e-6, atol=1e-7)
    many = jax.vmap(lambda fu: shade(gb, wd, lights, fu=fu))(
        jnp.array([0.0, 0.3, 1.0], jnp.float32)
    )
    np.testing.assert_allclose(np.asarray(many[1]), np.asarray(direct), rtol=2e-6, atol=1e-7)


@pytest.mark.parametrize(
    # the dalmatian: programs of its own (its features); the one-pass kernel's values on
    # it are checked in the default suite (test_one_pass.py)
    "preset",
    ["brown_dachshund", pytest.param("dalmatian", marks=pytest.mark.extensive), "tiger"],
)
def test_value_and_derivative_layouts_agree(sphere32, sphere64, preset):
    """The value is computed channel-first, derivatives per pixel (shading.py): same numbers."""
    from jaxfur.model._shading import _radiance_impl

    for (gb, lights), tol in ((sphere32, 2e-6), (sphere64, 1e-13)):
        wd = jaxfur.preset(preset).astype(gb.dtype)
        f = Features.of(gb, wd, 2)
        dirs = jnp.stack([jnp.asarray(l.direction, gb.dtype) for l in lights])
        cols = jnp.stack([jnp.asarray(l.color, gb.dtype) for l in lights])
        fu = jnp.asarray(0.7, gb.dtype)
        # compiled, not run op by op (the same computation, far quicker to run here)
        layout = eqx.filter_jit(_radiance_impl)
        a = layout(f, gb, wd, dirs, cols, fu, channels_first=True)
        b = layout(f, gb, wd, dirs, cols, fu, channels_first=False)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=tol, atol=tol)


@given(fu=st.floats(0, 1), m=st.floats(0, 1))
def test_wet_fields_with_kdskin_match_the_reference(fu, m):
    """(3.20) with Kdskin among the wet fields and a wetness map, against the float64
    reference: the reference's local wetness, its interpolation, its pixel."""
    N, T, E, L = [0, 0.1, 1], [1, 0.2, 0.3], [0.2, 0.4, 1], (0.3, -0.2, 1.0)
    wd = WetDry.from_dry(wet={"Kdskin": 0.55}).astype(jnp.float64)
    gb = pixel_gbuffer(N, T, E, wetness=[m])
    out = np.asarray(shade(gb, wd, [Light(L)], fu=fu))[:, 0, 0]
    P = interpolate(_pdict(wd.dry), _pdict(wd.wet), local_fu(fu, m))
    ref = shade_pixel(N, T, E, [0.5, 0.3, 0.2], P, [(L, [1.0, 1.0, 1.0])])
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12)
