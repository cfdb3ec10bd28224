"""The optional native forward kernel (``shade(..., kernel="native")``, model/_native.py).

Promises checked here:
- in its scope (float32 G-buffer, 0-d parameter fields) its image equals the JAX float32
  kernel's to float32 rounding (PROMISE_JAX, with a tighter regression bound beside it)
  and is as close to float64 as the JAX float32 kernel is (per case: the stiff cases'
  own bounds of ``stability_cases.py``; the scenes: REF_BOUND against the independent
  float64 reference ``tests/reference.py``, and against the JAX float64 kernel);
- cast shadows (GBuffer.visibility): light i's whole term times its plane, as the JAX
  kernel computes it (PROMISE_JAX) and as the float64 reference a light at a time does;
  a light shadowed everywhere is, to the bit, a light not there;
- the second, white lobe (R32: of the unshifted tangent, outside f_dir, untinted), with
  and without a shift, a first lobe, a skin plane and cast shadows: the float64 reference
  (REF_BOUND) and the JAX float32 kernel (PROMISE_JAX); its Ks2 and p2 vary with wetness
  (R33), at fu and at a wetness map's local wetness, from no lobe dry too;
- the surface shadow at the cosine shifted with the view (R36, wview): the float64
  reference (REF_BOUND) and the JAX float32 kernel (PROMISE_JAX), at normal, grazing and
  back-facing views;
- outside its scope, and where the extension is not built, ``kernel="native"`` gives the
  JAX kernel's image exactly;
- inside ``jit``/``vmap``/``grad``: the same values as the eager call, a batch per
  element, and JAX's own gradient.

Without the extension these tests skip, unless ``JAXFUR_REQUIRE_NATIVE=1`` (CI: .ci/run),
where they fail. Expensive cases (a JAX program of their own each) run with --extensive.
"""

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref
from conftest import pixel_gbuffer
from stability_cases import CASES, PAD_PIXEL, PIXELS

import jaxfur
from jaxfur import FIELDS, WET_FIELDS, Features, FurParams, Light, WetDry, shade
from jaxfur.model import _native, native_available

REQUIRE = os.environ.get("JAXFUR_REQUIRE_NATIVE") == "1"

# native against the JAX float32 kernel (both float32; glibc's transcendentals, not XLA's)
PROMISE_JAX = 2e-6
REGRESSION_JAX = 3e-7  # measured 6.0e-8 (24x24 sphere, every preset at fu 0 / 0.5 / 1)
# against float64 (JAX's float64 kernel or tests/reference.py), values O(1): what the JAX
# float32 kernel is promised (test_shading / test_stability), and a regression bound
REF_BOUND = 2e-5
# measured: 1.8e-7 against tests/reference.py (the structures), 9.3e-8 against the JAX
# float64 kernel (the presets; the JAX float32 kernel: 9.3e-8 too)
REF_REGRESSION = 1e-6
LIGHTS3 = (
    Light((0.3, 0.8, 0.6)),
    Light((-0.6, 0.2, 0.7), (0.9, 0.7, 0.5)),
    Light((0.0, -0.3, 1.0), (0.2, 0.4, 1.0)),
)


@pytest.fixture(autouse=True)
def _built(request):
    if request.node.name.startswith("test_unbuilt"):  # runs with or without it
        return
    if not native_available():
        if REQUIRE:
            pytest.fail("JAXFUR_REQUIRE_NATIVE=1 but jaxfur.model._native_ext is not built")
        pytest.skip("the native extension is not built (pip install . with a C compiler)")


def _err(a, b, mask=None):
    d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    return float((d if mask is None else d[:, mask]).max())


def test_builds_with_the_models_constants():
    """The constants compiled into the C source are the Python model's (setup.py)."""
    from jaxfur.model import _opacity, _tangents, _wetness

    c = _native._load().constants()
    assert c["C_SATURATE"] == _opacity.C_SATURATE
    assert c["WETNESS_FLOOR"] == np.float32(_wetness.WETNESS_FLOOR)
    assert c["TANGENT_MAP_MIN_LENGTH"] == np.float32(_tangents.TANGENT_MAP_MIN_LENGTH)
    assert c["TABLE_X"] == _wetness.TABLE_3_1_MAP_VALUES
    assert c["TABLE_Y"] == _wetness.TABLE_3_1_LEVELS
    assert _native.native_info()["isa"] in ("avx512f", "avx2", "default")


# -- the scene: every preset at fu 0, 0.5, 1, against JAX float32 and float64 -------------

PRESET_CASES = [(name, fu) for name in jaxfur.PRESETS for fu in (0.0, 0.5, 1.0)]


@pytest.fixture(scope="module")
def sphere_programs(sphere32):
    """One general JAX program per dtype serves every preset and fu (traced values)."""
    gb32, lights = sphere32
    f = Features.of(gb32, jaxfur.preset("tiger"), len(lights)).general()
    return f


@pytest.mark.parametrize(("name", "fu"), PRESET_CASES)
def test_presets_match_jax_float32(sphere32, sphere_programs, name, fu):
    """The sphere with a wetness map, a tangent map and a mask, 2 lights."""
    gb, lights = sphere32
    p = jaxfur.preset(name)
    assert _native.out_of_scope(gb, p) is None
    nat = shade(gb, p, lights, fu=fu, kernel="native")  # its own specialised flags
    j32 = shade(gb, p, lights, fu=fu, features=sphere_programs)
    assert nat.dtype == jnp.float32 and nat.shape == j32.shape
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    outside = ~np.asarray(gb.mask)
    assert (np.asarray(nat)[:, outside] == 0).all()


@pytest.mark.extensive  # a float64 program of its own (the default suite: the reference)
@pytest.mark.parametrize(("name", "fu"), PRESET_CASES)
def test_presets_match_jax_float64(sphere32, sphere64, sphere_programs, name, fu):
    gb, lights = sphere32
    gb64, _ = sphere64
    p = jaxfur.preset(name)
    nat = shade(gb, p, lights, fu=fu, kernel="native")
    j32 = shade(gb, p, lights, fu=fu, features=sphere_programs)
    j64 = shade(gb64, p, lights, fu=fu, features=sphere_programs)
    e64, e64_jax = _err(nat, j64), _err(j32, j64)
    assert e64 <= REF_BOUND and e64 <= REF_REGRESSION, (e64, e64_jax)


# -- structures against the independent float64 reference (no JAX program needed) --------


def _pixels(k, seed, skin=False, wetness=False, drying=False, tangent_map=False, mask=False):
    """``k`` well-conditioned pixels (E and the lights above the surface, T away from E and
    L: where tests/reference.py, which has no guards, is valid) as a 1 x k G-buffer."""
    rng = np.random.default_rng(seed)
    N = rng.normal(size=(k, 3)) * 0.2 + [0, 0, 1]
    T = np.cross(N, rng.normal(size=(k, 3))) + 0.3 * N
    E = N + rng.normal(size=(k, 3)) * 0.4
    extra = {}
    if skin:
        extra["skin"] = rng.uniform(0.1, 0.9, size=(k, 3))
    if wetness:
        extra["wetness"] = rng.uniform(0, 1, size=k)
    if drying:
        extra["drying"] = rng.uniform(0, 1, size=k)
    if tangent_map:
        tm = rng.uniform(0, 1, size=(k, 3))
        tm[::5] = 128 / 255  # ~zero texels: the mesh tangent (SPEC 4)
        extra["tangent_map"] = tm
    if mask:
        extra["mask"] = rng.uniform(size=k) > 0.3
    alb = rng.uniform(0.1, 0.9, size=(k, 3))
    return dict(N=N, T=T, E=E, albedo=alb, **extra)


def _reference(px, params, lights, fu, drying):
    """tests/reference.py per pixel: the local wetness (SPEC 5.2), the decoded tangent
    (SPEC 4), then shade_pixel."""
    k = len(px["N"])
    out = np.zeros((3, 1, k))
    conv = params.dry.specular if isinstance(params, WetDry) else params.specular
    for i in range(k):
        T = px["T"][i]
        if "tangent_map" in px:
            v = 2 * np.asarray(px["tangent_map"][i], np.float64) - 1
            if np.linalg.norm(v) > 0.02:
                T = v
        if isinstance(params, WetDry):
            f = fu
            m = None
            if drying and "drying" in px:
                m = px["drying"][i]
            elif drying and "wetness" in px:
                m = 1 - px["wetness"][i]
            elif not drying and "wetness" in px:
                m = px["wetness"][i]
            if m is not None:
                f = ref.local_fu(fu, float(m))
            P = ref.interpolate(_dict(params.dry), _dict(params.wet), f)
        else:
            P = _dict(params)
        sk = px["skin"][i] if "skin" in px else None
        lt = [
            (np.asarray(l.direction, np.float64), np.asarray(l.color, np.float64)) for l in lights
        ]
        v = ref.shade_pixel(px["N"][i], T, px["E"][i], px["albedo"][i], P, lt, sk, conv)
        if "mask" in px and not px["mask"][i]:
            v = [0.0, 0.0, 0.0]
        out[:, 0, i] = v
    return out


def _dict(p):
    return {n: float(getattr(p, n)) for n in FIELDS}


STRUCTURES = {
    # name: (pixel options, params, lights, fu, drying)
    "dry_furparams_2_lights": ({}, FurParams(), "2", None, False),
    "one_light_goldman": ({}, FurParams(specular="goldman"), "1", None, False),
    "three_lights_tint_shift": ({}, FurParams(tint=0.6, shift=-0.3, Ks=0.4), "3", None, False),
    "goldman_shift": ({}, FurParams(specular="goldman", shift=0.4), "3", None, False),
    "skin_mask": ({"skin": True, "mask": True}, FurParams(Kdskin=0.7), "2", None, False),
    "ni_inf_no_surface": ({}, FurParams(ni=math.inf, rho_surface=0.0), "2", None, False),
    "equal_rho_no_specular_no_s": (
        {},
        FurParams(rho_reflect=0.4, rho_transmit=0.4, Ks=0.0, s=0.0),
        "2",
        None,
        False,
    ),
    "wetdry_global_fu": ({}, jaxfur.preset("tiger"), "2", 0.5, False),
    "wetness_map": ({"wetness": True}, jaxfur.preset("dalmatian"), "3", 0.4, False),
    "wetness_map_drying_default": ({"wetness": True}, jaxfur.preset("dog"), "2", 0.6, True),
    "drying_map": (
        {"wetness": True, "drying": True},
        jaxfur.preset("basset"),
        "2",
        0.3,
        True,
    ),
    "tangent_map_skin_mask_wet": (
        {"tangent_map": True, "skin": True, "mask": True, "wetness": True},
        WetDry.from_dry(specular="goldman", tint=0.3, shift=0.2, Kdskin=0.8),
        "3",
        0.7,
        False,
    ),
}
_LIGHTS = {
    "1": (Light((0.2, 0.3, 0.9), (1.0, 0.9, 0.7)),),
    "2": (Light((0.3, 0.8, 0.6)), Light((-0.6, 0.2, 0.7), (0.9, 0.7, 0.5))),
    "3": LIGHTS3,
}


@pytest.mark.parametrize("name", STRUCTURES)
def test_structures_match_the_float64_reference(name):
    opts, params, lk, fu, drying = STRUCTURES[name]
    px = _pixels(40, seed=len(name), **{k: v for k, v in opts.items()})
    extra = {k: px[k] for k in ("skin", "wetness", "drying", "tangent_map", "mask") if k in px}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    lights = _LIGHTS[lk]
    assert _native.out_of_scope(gb, params) is None
    nat = shade(gb, params, lights, fu=fu, drying=drying, kernel="native")
    want = _reference(px, params, lights, fu if fu is not None else 0.0, drying)
    e = _err(nat, want)
    assert e <= REF_BOUND and e <= REF_REGRESSION, e


def test_every_light_tail_specialisation_matches_the_float64_reference():
    """The kernel's tail (K_dihedral, f_surface, psi_specular, tint, hair shadow, skin) is
    compiled once per combination of those terms: each of the 48 against tests/reference.py
    (specular off: Ks = 0; tint only with specular)."""
    px = _pixels(12, seed=7, skin=True)
    lights = _LIGHTS["2"]
    checked = 0
    for spec, tint, skin, surface, directional, hair in np.ndindex(2, 2, 2, 2, 2, 2):
        if tint and not spec:
            continue
        params = FurParams(
            Ks=0.35 if spec else 0.0,
            tint=0.6 if tint else 0.0,
            rho_surface=0.7 if surface else 0.0,
            rho_reflect=0.9,
            rho_transmit=0.3 if directional else 0.9,
            s=0.6 if hair else 0.0,
            Kdskin=0.7,
        )
        sub = {k: px[k] for k in ("N", "T", "E", "albedo")} | ({"skin": px["skin"]} if skin else {})
        gb = pixel_gbuffer(
            sub["N"], sub["T"], sub["E"], albedo=sub["albedo"], dtype=jnp.float32,
            **({"skin": sub["skin"]} if skin else {}),
        )  # fmt: skip
        f = Features.of(gb, params, len(lights))
        assert (f.specular, f.tint, f.skin) == (bool(spec), bool(tint), bool(skin))
        assert (f.surface_shadow, f.directional, f.hair_shadow) == (
            bool(surface), bool(directional), bool(hair),
        )  # fmt: skip
        nat = shade(gb, params, lights, kernel="native")
        e = _err(nat, _reference(sub, params, lights, 0.0, False))
        assert e <= REF_BOUND and e <= REF_REGRESSION, (spec, tint, skin, surface, directional, e)
        checked += 1
    assert checked == 48


def test_zero_lights_are_black(sphere32):
    gb, _ = sphere32
    out = shade(gb, FurParams(), [], kernel="native")
    assert out.shape == (3, *gb.shape) and (np.asarray(out) == 0).all()


# -- cast shadows (GBuffer.visibility): light i's whole term, hair and skin, times V_i -----


def _random_visibility(n, shape, seed):
    """``n`` planes of ``shape`` in [0, 1]: random, with whole rows in shadow (0) and lit
    (1); in a single row (``shape`` (k,) or (1, k)), those pixels."""
    v = np.random.default_rng(seed).uniform(0, 1, (n, *shape))
    rows = v if len(shape) == 2 and shape[0] > 1 else v.reshape(n, -1)
    rows[:, ::3] = 0.0
    rows[:, 1::5] = 1.0
    return v


# name: (skin plane, lights). Measured: 4.5e-8 and 6.0e-8 against the JAX float32 kernel,
# <= 1.0e-7 against tests/reference.py (the next test)
CAST_CASES = {"one_light": (False, _LIGHTS["1"]), "three_lights_skin": (True, LIGHTS3)}


@pytest.mark.parametrize("name", CAST_CASES)
def test_cast_shadows_match_jax_float32(sphere32, name):
    """The sphere (wetness map, tangent map, mask) with visibility planes, without and with
    a skin plane, 1 and 3 lights (a JAX program of its own each; every combination of the
    two against float64: the next test). Light 0 is also shadowed over rows 9-14, which
    hold a whole block of the kernel (pixels 256-319)."""
    skin, lights = CAST_CASES[name]
    gb, _ = sphere32
    v = _random_visibility(len(lights), gb.shape, seed=len(name))
    v[0, 9:15] = 0.0
    extra = {"visibility": jnp.asarray(v, jnp.float32)}
    if skin:
        rng = np.random.default_rng(5)
        extra["skin"] = jnp.asarray(rng.uniform(0.1, 0.9, (3, *gb.shape)), jnp.float32)
    gbv = dataclasses.replace(gb, **extra)
    p = jaxfur.preset("tiger")
    f = Features.of(gbv, p, len(lights))
    assert f.cast_shadow and f.skin == skin and _native.out_of_scope(gbv, p) is None
    nat = shade(gbv, p, lights, fu=0.5, kernel="native")
    j32 = shade(gbv, p, lights, fu=0.5)
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    # the planes matter here (the agreement is not that of two unshadowed images)
    unshadowed = shade(
        dataclasses.replace(gbv, visibility=None), p, lights, fu=0.5, kernel="native"
    )
    assert _err(nat, unshadowed) > 0.05


@pytest.mark.parametrize(("skin", "n"), [(False, 1), (False, 3), (True, 1), (True, 3)])
def test_cast_shadows_match_the_float64_reference(skin, n):
    """sum_i V_i lambda_i, lambda_i from tests/reference.py a light at a time (which knows
    nothing of visibility), on 40 masked pixels: V 0 at every third pixel, 1 at every
    fifth, random between; with 3 lights, light 0 shadowed at every pixel."""
    px = _pixels(40, seed=11 + n, skin=skin, mask=True)
    lights = _LIGHTS[str(n)]
    v = _random_visibility(n, (40,), seed=n)
    if n == 3:
        v[0] = 0.0
    extra = {k: px[k] for k in ("skin", "mask") if k in px}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    gb = dataclasses.replace(gb, visibility=jnp.asarray(v[:, None, :], jnp.float32))
    params = FurParams(Kdskin=0.7, tint=0.3, shift=0.2)
    assert _native.out_of_scope(gb, params) is None
    nat = shade(gb, params, lights, kernel="native")
    want = sum(v[i] * _reference(px, params, lights[i : i + 1], 0.0, False) for i in range(n))
    e = _err(nat, want)
    assert e <= REF_BOUND and e <= REF_REGRESSION, e


def test_a_shadowed_light_is_a_light_not_there(sphere32):
    """V_i = 0 everywhere: the image without light i, to the bit (the lights add into the
    sum in turn; a shadowed one adds nothing). V = 1 everywhere: the image without planes."""
    gb, _ = sphere32
    p = jaxfur.preset("dalmatian")
    v = _random_visibility(3, gb.shape, seed=4)
    v[1] = 0.0
    vis = jnp.asarray(v, jnp.float32)
    a = shade(dataclasses.replace(gb, visibility=vis), p, LIGHTS3, fu=0.4, kernel="native")
    two = (LIGHTS3[0], LIGHTS3[2])
    b = shade(dataclasses.replace(gb, visibility=vis[::2]), p, two, fu=0.4, kernel="native")
    assert (np.asarray(a) == np.asarray(b)).all()
    ones = dataclasses.replace(gb, visibility=jnp.ones((3, *gb.shape), jnp.float32))
    lit = shade(ones, p, LIGHTS3, fu=0.4, kernel="native")
    plain = shade(gb, p, LIGHTS3, fu=0.4, kernel="native")
    assert (np.asarray(lit) == np.asarray(plain)).all()
    assert _err(a, plain) > 0.05  # light 1 does light the sphere


def test_cast_shadows_under_jit_and_vmap():
    """The visibility planes through the callback, jitted and batched (a batch of planes:
    the second has the lights' planes swapped), equal the eager kernel per element."""
    gb, lights = _tiny()
    vis = jnp.asarray(_random_visibility(2, gb.shape, seed=6), jnp.float32)
    batch = jnp.stack([vis, vis[::-1]])
    p = jaxfur.preset("tiger").astype(jnp.float32)

    def with_vis(v, q, features=None):
        gbv = dataclasses.replace(gb, visibility=v)
        return shade(gbv, q, lights, fu=0.3, kernel="native", features=features)

    out = jax.jit(jax.vmap(with_vis, in_axes=(0, None)))(batch, p)
    # traced parameters take the general flags: the eager calls are given the same ones
    f = Features.of(dataclasses.replace(gb, visibility=vis), p, len(lights)).general()
    for i in range(2):
        assert (np.asarray(out[i]) == np.asarray(with_vis(batch[i], p, f))).all()
    assert not (np.asarray(out[0]) == np.asarray(out[1])).all()


def test_visibility_argument_is_checked():
    """The C entry point checks the planes' size (n_lights x hw float32) like the other
    buffers', and that the cast-shadow flag has its planes."""
    ext = _native._load()
    hw, n = 5, 2
    rng = np.random.default_rng(0)
    planes = [rng.uniform(0.1, 1, 3 * hw).astype(np.float32) for _ in range(4)]
    dirs = np.asarray([[0.3, 0.8, 0.6], [-0.6, 0.2, 0.7]], np.float32)
    colors = np.ones((n, 3), np.float32)
    pvec = np.asarray(_native._param_values(FurParams(), 0.0), np.float32)
    flags = _native.flags_of(Features(n_lights=n, cast_shadow=True))
    assert flags & (1 << _native._FLAG_BITS.index("cast_shadow"))

    def call(vis, flags=flags):
        out = np.full((3, hw), np.nan, np.float32)
        ext.shade(hw, out, *planes, None, None, None, None, vis, None, dirs, colors, pvec, n,
                  flags, 1)  # fmt: skip
        return out

    with pytest.raises(ValueError, match="visibility must be a C-contiguous buffer of 10 float"):
        call(np.ones(hw, np.float32))
    with pytest.raises(ValueError, match="visibility must be"):
        call(np.ones(2 * hw, np.float64))
    with pytest.raises(ValueError, match="a flag names a missing plane"):
        call(None)
    lit = call(np.ones(n * hw, np.float32))
    assert np.isfinite(lit).all() and (lit > 0).all()
    assert (call(np.zeros(n * hw, np.float32)) == 0).all()
    assert (call(None, flags & ~(1 << _native._FLAG_BITS.index("cast_shadow"))) == lit).all()


# -- the second, white lobe (R32): the unshifted T's lobe, outside f_dir, untinted ---------

# f_dir far from 1 (rho_transmit 0.02), f_surface below 1 on most pixels (N.L in [0.4,
# 0.95]), a tint, a hair shadow: a lobe multiplied by f_dir, tinted, left without f_surface
# or w_hair, at p instead of p2, or of the shifted tangent misses the reference by 3e-2 or
# more in every case it touches (measured on kernels mutated so)
_LOBE2 = dict(Ks2=0.3, p2=30.0, tint=0.5, wmin=0.4, wmax=0.95, Kdskin=0.7)
# name: (skin plane, visibility planes, params); with a first lobe and no shift the kernel
# takes the second's power from the first's logarithm, otherwise from a base of its own.
# Measured: <= 1.9e-7 against tests/reference.py (values up to ~1.1; 5.1e-7 over every
# combination of shift, skin, Ks, tint, f_surface, s and convention)
SECOND_LOBE_CASES = {
    "no_shift": (False, False, FurParams(Ks=0.4, **_LOBE2)),
    "shift_goldman": (False, False, FurParams(Ks=0.4, shift=0.3, specular="goldman", **_LOBE2)),
    "no_shift_skin_goldman": (True, False, FurParams(Ks=0.4, specular="goldman", **_LOBE2)),
    "shift_skin": (True, False, FurParams(Ks=0.4, shift=-0.3, **_LOBE2)),
    "no_first_lobe": (False, False, FurParams(Ks=0.0, **_LOBE2)),
    "shift_skin_cast_shadows": (True, True, FurParams(Ks=0.4, shift=0.3, **_LOBE2)),
}


@pytest.mark.parametrize("name", SECOND_LOBE_CASES)
def test_second_lobe_matches_the_float64_reference(name):
    """40 masked pixels, 3 lights; with cast shadows sum_i V_i lambda_i (the reference a
    light at a time)."""
    skin, cast, params = SECOND_LOBE_CASES[name]
    px = _pixels(40, seed=21 + len(name), skin=skin, mask=True)
    extra = {k: px[k] for k in ("skin", "mask") if k in px}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    lights = LIGHTS3
    if cast:
        v = _random_visibility(3, (40,), seed=9)
        gb = dataclasses.replace(gb, visibility=jnp.asarray(v[:, None, :], jnp.float32))
        want = sum(v[i] * _reference(px, params, lights[i : i + 1], 0.0, False) for i in range(3))
    else:
        want = _reference(px, params, lights, 0.0, False)
    f = Features.of(gb, params, len(lights))
    assert f.second_lobe and (f.specular, f.shift) == (params.Ks != 0, params.shift != 0)
    assert (f.skin, f.cast_shadow, f.tint) == (skin, cast, params.Ks != 0)
    assert _native.out_of_scope(gb, params) is None
    nat = shade(gb, params, lights, kernel="native")
    e = _err(nat, want)
    assert e <= REF_BOUND and e <= REF_REGRESSION, e
    # the lobe is there (the agreement is not that of two images without it)
    assert _err(nat, shade(gb, params.replace(Ks2=0.0), lights, kernel="native")) > 0.1


@pytest.mark.parametrize("shift", [0.0, 0.25])
def test_second_lobe_matches_jax_float32(sphere32, sphere_programs, shift):
    """The sphere (wetness map, tangent map, mask), tiger wet and dry with a second lobe,
    against the JAX float32 kernel's general program (the presets' test: no program of its
    own). Measured: 1.0e-7."""
    gb, lights = sphere32
    kw = {"Ks2": 0.3, "p2": 30.0, "tint": 0.3, "shift": shift}
    p = jaxfur.preset("tiger")
    p = WetDry(p.dry.replace(**kw), p.wet.replace(**kw)).astype(jnp.float32)
    f = Features.of(gb, p, len(lights))
    assert f.second_lobe and f.shift == (shift != 0)
    nat = shade(gb, p, lights, fu=0.5, kernel="native")  # its own specialised flags
    j32 = shade(gb, p, lights, fu=0.5, features=sphere_programs)
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    no_lobe = WetDry(p.dry.replace(Ks2=0.0), p.wet.replace(Ks2=0.0))
    no_lobe = shade(gb, no_lobe, lights, fu=0.5, kernel="native")
    assert _err(nat, no_lobe) > 0.05


@pytest.mark.parametrize("shift", [0.0, 0.25])
def test_the_facet_factor_matches_jax_float32(sphere32, sphere_programs, shift):
    """The second lobe's facet factor (R34; F_FACET), its exponent 6 dry and 40 wet, on the
    sphere (wetness map: q2 per pixel), with and without a shift (the second lobe's own
    base or the first's), and the first lobe's back-scattering factor (R35, F_LOBE_K),
    against the JAX float32 kernel's general program."""
    gb, lights = sphere32
    kw = {"Ks2": 0.3, "p2": 30.0, "tint": 0.3, "shift": shift, "qK": 1.5}  # and R35
    p = jaxfur.preset("tiger")
    p = WetDry(p.dry.replace(**kw, q2=6.0), p.wet.replace(**kw, q2=40.0)).astype(jnp.float32)
    f = Features.of(gb, p, len(lights))
    assert f.facet and _native.flags_of(f) & (1 << _native._FLAG_BITS.index("facet"))
    assert f.lobe_k and _native.flags_of(f) & (1 << _native._FLAG_BITS.index("lobe_k"))
    assert _native.out_of_scope(gb, p) is None
    nat = shade(gb, p, lights, fu=0.5, kernel="native")
    j32 = shade(gb, p, lights, fu=0.5, features=sphere_programs)
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    no_facet = WetDry(p.dry.replace(q2=0.0), p.wet.replace(q2=0.0))
    assert _err(nat, shade(gb, no_facet, lights, fu=0.5, kernel="native")) > 0.01
    assert len(_native._param_values(p, 0.5)) == _native._N_PARAMS == 32


@pytest.mark.parametrize("rho_transmit", [0.02, 1.0])
def test_the_lobe_factors_match_the_float64_reference(rho_transmit):
    """The facet factor (R34, q2 = 12) and the first lobe's back-scattering factor (R35, qK
    = 2; with rho_transmit = rho_reflect, K of that factor alone): 40 masked pixels, 3
    lights, a skin plane and cast shadows, against tests/reference.py, which computes the
    factors as cos(beta/2)^(2 q2) from the facet's angle and cos(phi/2)^(2 qK) from the
    dihedral angle. Measured: 6.3e-8."""
    params = FurParams(Ks=0.4, shift=0.3, q2=12.0, qK=2.0, **_LOBE2, rho_transmit=rho_transmit)
    assert Features.of(pixel_gbuffer([0, 0, 1], [1, 0, 0], [0, 0, 1]), params, 3).lobe_k
    px = _pixels(40, seed=77, skin=True, mask=True)
    extra = {k: px[k] for k in ("skin", "mask") if k in px}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    v = _random_visibility(3, (40,), seed=9)
    gb = dataclasses.replace(gb, visibility=jnp.asarray(v[:, None, :], jnp.float32))
    want = sum(v[i] * _reference(px, params, LIGHTS3[i : i + 1], 0.0, False) for i in range(3))
    nat = shade(gb, params, LIGHTS3, kernel="native")
    e = _err(nat, want)
    assert e <= REF_BOUND and e <= REF_REGRESSION, e
    assert _err(nat, shade(gb, params.replace(q2=0.0), LIGHTS3, kernel="native")) > 0.01
    assert _err(nat, shade(gb, params.replace(qK=0.0), LIGHTS3, kernel="native")) > 0.01


# -- the view terminator (R36): f_surface at N.L + wview (1 - clamp(N.E, 0, 1)) ------------

# a surface shadow that matters (rho_surface 0.9, its ramp over N.L in [-0.1, 0.6]) under
# low lights (N.L from -0.34 to 0.77 on the pixels), a first and a second lobe (whose
# weight carries f_surface too: second_weights), a tint, a skin plane. At wview 0.35 a
# shadow at N.E instead of 1 - N.E, shifted by wview alone, without the clamp of N.E, or
# with the second lobe's f_surface unshifted misses the reference by 6.2e-2 or more
# (measured on tests/reference.py mutated so)
_TERMINATOR = dict(rho_surface=0.9, wmin=-0.1, wmax=0.6, Ks=0.4, Ks2=0.3, p2=30.0, tint=0.5)
_LOW_LIGHTS = (
    Light((0.9, 0.3, 0.25)),
    Light((-0.7, 0.5, 0.1), (0.9, 0.7, 0.5)),
    Light((0.1, -0.8, 0.45), (0.2, 0.4, 1.0)),
)


def _terminator_pixels(k, seed):
    """_pixels (a skin plane, a mask) with views from the normal (N.E = 1) to grazing (N.E
    = 0.05) and, on every fifth pixel, from behind (N.E in [-0.3, -0.1]: clamp(N.E) = 0,
    the opaque view of alpha_f): E = c N + sqrt(1 - c^2) B, B the unit N x T (T kept away
    from E)."""
    px = _pixels(k, seed, skin=True, mask=True)
    N = px["N"] / np.linalg.norm(px["N"], axis=1, keepdims=True)
    B = np.cross(N, px["T"])
    B /= np.linalg.norm(B, axis=1, keepdims=True)
    c = np.random.default_rng(seed).permutation(np.linspace(0.05, 1.0, k))
    c[::5] = np.linspace(-0.3, -0.1, len(c[::5]))
    px["E"] = c[:, None] * N + np.sqrt(1 - c**2)[:, None] * B
    return px


@pytest.mark.parametrize("wview", [0.0, 0.35, 1.0])
def test_the_view_terminator_matches_the_float64_reference(wview):
    """The surface shadow at the cosine shifted with the view (R36, F_VIEW_TERMINATOR): 40
    masked pixels from normal to grazing views and from behind, 3 low lights, against
    tests/reference.py, which clamps N.E to [0, 1]. Measured: 1.1e-7 to 1.5e-7 (values up
    to ~0.9; the JAX float32 kernel: 9.0e-8); with wview > 0 the image is 3.1e-1 (0.35) and
    5.4e-1 (1.0) away from wview = 0's."""
    params = FurParams(**_TERMINATOR, Kdskin=0.7, wview=wview)
    px = _terminator_pixels(40, seed=36)
    extra = {k: px[k] for k in ("skin", "mask")}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    f = Features.of(gb, params, len(_LOW_LIGHTS))
    assert f.surface_shadow and f.second_lobe and f.view_terminator == (wview != 0)
    bit = 1 << _native._FLAG_BITS.index("view_terminator")
    assert bool(_native.flags_of(f) & bit) == (wview != 0)
    assert _native.out_of_scope(gb, params) is None
    nat = shade(gb, params, _LOW_LIGHTS, kernel="native")
    want = _reference(px, params, _LOW_LIGHTS, 0.0, False)
    e = _err(nat, want)
    assert e <= REF_BOUND and e <= REF_REGRESSION, e
    if wview:  # the shift matters here (the agreement is not that of two unshifted images)
        unshifted = shade(gb, params.replace(wview=0.0), _LOW_LIGHTS, kernel="native")
        assert _err(nat, unshifted) > 1e-2


@pytest.mark.parametrize("wview", [0.0, 0.35, 1.0])
def test_the_view_terminator_matches_jax_float32(sphere32, sphere_programs, wview):
    """The sphere (N.E from 0.09 at its rim to 1, N.L from -0.99 to 1; wetness map, tangent
    map, mask), tiger wet and dry with the surface shadow of _TERMINATOR shifted with the
    view (R36), against the JAX float32 kernel's general program. Measured: 1.0e-7 to
    1.2e-7; with wview > 0 the image is 1.5e-1 (0.35) and 3.5e-1 (1.0) away from wview =
    0's."""
    gb, lights = sphere32
    kw = dict(_TERMINATOR, wview=wview)
    p = jaxfur.preset("tiger")
    p = WetDry(p.dry.replace(**kw), p.wet.replace(**kw)).astype(jnp.float32)
    f = Features.of(gb, p, len(lights))
    assert f.surface_shadow and f.view_terminator == (wview != 0)
    assert _native.out_of_scope(gb, p) is None
    nat = shade(gb, p, lights, fu=0.5, kernel="native")  # its own specialised flags
    j32 = shade(gb, p, lights, fu=0.5, features=sphere_programs)
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    if wview:
        unshifted = WetDry(p.dry.replace(wview=0.0), p.wet.replace(wview=0.0))
        assert _err(nat, shade(gb, unshifted, lights, fu=0.5, kernel="native")) > 1e-2


# -- the second lobe's wetness (R33): Ks2 and p2 interpolated per pixel like Ks and p ------

# dry -> wet: Ks2 0.3 -> 0.6 and p2 30 -> 70, or from no lobe dry (Ks2 0 -> 0.6: the lobe
# must still be computed, Features.second_lobe reads both sets); the other wet fields by the
# SPEC ratios
_WET_LOBE2 = dict(Ks2=0.3, p2=30.0, wet={"Ks2": 0.6, "p2": 70.0})
_WET_LOBE2_FROM_0 = dict(Ks2=0.0, p2=30.0, wet={"Ks2": 0.6, "p2": 70.0})
# name: (wetness map on the pixels, params), at fu 0.5; with a first lobe and no shift the
# kernel takes the second's power from the first's logarithm (pow_again_), otherwise from
# a base of its own (pow_block_)
SECOND_LOBE_WET_CASES = {
    "global_fu": (False, WetDry.from_dry(tint=0.5, wmin=0.4, wmax=0.95, **_WET_LOBE2)),
    "global_fu_shift": (False, WetDry.from_dry(shift=0.3, **_WET_LOBE2)),
    "wetness_map": (True, WetDry.from_dry(specular="goldman", **_WET_LOBE2)),
    "dry_zero_wetness_map": (True, WetDry.from_dry(tint=0.5, **_WET_LOBE2_FROM_0)),
    "dry_zero_no_first_lobe": (False, WetDry.from_dry(Ks=0.0, **_WET_LOBE2_FROM_0)),
}


def _lobe2_as_dry(p):
    """``p`` with the wet Ks2 and p2 the dry ones (the kernel before R33)."""
    return WetDry(p.dry, p.wet.replace(Ks2=p.dry.Ks2, p2=p.dry.p2))


@pytest.mark.parametrize("name", SECOND_LOBE_WET_CASES)
def test_second_lobe_wetness_matches_the_float64_reference(name):
    """40 masked pixels, 3 lights, fu 0.5: tests/reference.py at the pixel's wetness (fu,
    or the local wetness of its wetness-map value), which interpolates Ks2 and p2 with the
    other WET fields. Measured: 1.1e-7 to 2.1e-7 (the JAX float32 kernel: 1.1e-7 to
    1.9e-7; values up to ~1.0); the image with the dry Ks2 and p2 at every pixel is 4.2e-2
    or more away in every case."""
    wet, params = SECOND_LOBE_WET_CASES[name]
    px = _pixels(40, seed=31 + len(name), mask=True, wetness=wet)
    extra = {k: px[k] for k in ("wetness", "mask") if k in px}
    gb = pixel_gbuffer(px["N"], px["T"], px["E"], albedo=px["albedo"], dtype=jnp.float32, **extra)
    f = Features.of(gb, params, len(LIGHTS3))
    assert f.second_lobe and f.wet_dry and f.local_wetness == wet
    assert (f.specular, f.shift) == (float(params.dry.Ks) != 0, float(params.dry.shift) != 0)
    assert _native.out_of_scope(gb, params) is None
    nat = shade(gb, params, LIGHTS3, fu=0.5, kernel="native")
    e = _err(nat, _reference(px, params, LIGHTS3, 0.5, False))
    assert e <= REF_BOUND and e <= REF_REGRESSION, e
    # the wet Ks2 and p2 matter here (the agreement is not that of the dry lobe's image)
    as_dry = shade(gb, _lobe2_as_dry(params), LIGHTS3, fu=0.5, kernel="native")
    assert _err(nat, as_dry) > 1e-2


@pytest.mark.parametrize(("ks2_dry", "shift"), [(0.3, 0.0), (0.0, 0.25)])
def test_second_lobe_wetness_map_matches_jax_float32(sphere32, sphere_programs, ks2_dry, shift):
    """The sphere (its wetness map: a local wetness per pixel, tangent map, mask), tiger
    with a second lobe of dry Ks2 ``ks2_dry`` (0: none dry) and p2 30, wet Ks2 0.6 and p2
    70, at fu 0.5, against the JAX float32 kernel's general program. Measured: 1.2e-7 and
    8.9e-8; the image with the dry Ks2 and p2 at every pixel is 6.7e-2 or more away."""
    gb, lights = sphere32
    t = jaxfur.preset("tiger")
    kw = {"tint": 0.3, "shift": shift, "p2": 30.0}
    p = WetDry(t.dry.replace(Ks2=ks2_dry, **kw), t.wet.replace(Ks2=0.6, **kw | {"p2": 70.0}))
    p = p.astype(jnp.float32)
    f = Features.of(gb, p, len(lights))
    assert f.second_lobe and f.local_wetness and f.wetness_map and f.shift == (shift != 0)
    nat = shade(gb, p, lights, fu=0.5, kernel="native")  # its own specialised flags
    j32 = shade(gb, p, lights, fu=0.5, features=sphere_programs)
    e = _err(nat, j32)
    assert e <= PROMISE_JAX and e <= REGRESSION_JAX, e
    as_dry = shade(gb, _lobe2_as_dry(p), lights, fu=0.5, kernel="native")
    assert _err(nat, as_dry) > 5e-2


# -- the stiff cases: finite, and the JAX float32 kernel's own bound against float64 -------


@pytest.fixture(scope="module")
def stiff_reference():
    """The JAX float64 kernel's image of every case, one general program (traced params)."""
    out = {}
    for name in CASES:
        gb, p, lights, n = _stiff_scene(name, jnp.float64)
        f = Features.of(gb, p, 1).general()
        out[name] = np.asarray(shade(gb, p, lights, features=f))[:, :, :n]
    return out


def _stiff_scene(name, dtype):
    pix, L, ov, _ = CASES[name]
    n = len(pix)
    N, T, E = zip(*(list(pix) + [PAD_PIXEL] * (PIXELS - n)))
    gb = pixel_gbuffer(N, T, E, albedo=(0.6, 0.4, 0.2), dtype=dtype)
    return gb, FurParams(**ov, specular="goldman"), [Light(tuple(L), (1.0, 0.9, 0.7))], n


@pytest.mark.extensive  # a float64 program of its own (the default suite: test_stability)
@pytest.mark.parametrize("name", CASES)
def test_stiff_cases_finite_and_within_the_float32_bound(stiff_reference, name):
    gb, p, lights, n = _stiff_scene(name, jnp.float32)
    nat = np.asarray(shade(gb, p, lights, kernel="native"))[:, :, :n]
    assert np.isfinite(nat).all()
    assert _err(nat, stiff_reference[name]) <= CASES[name][3]


def test_stiff_cases_finite_and_bounded():
    """Every stiff case (the native kernel compiles nothing): finite values in [0, the
    energy bound of (3.8, 3.16-3.19)] in both conventions. Their float64 comparison, a
    program of its own: the extensive test above."""
    for name in CASES:
        for conv in ("goldman", "mirror"):
            gb, p, lights, n = _stiff_scene(name, jnp.float32)
            p = p.replace(specular=conv)
            nat = np.asarray(shade(gb, p, lights, kernel="native"))[:, :, :n]
            rho = max(float(p.rho_reflect), float(p.rho_transmit))
            alb = np.asarray((0.6, 0.4, 0.2))
            per = np.maximum(rho * (float(p.Kd) * alb + float(p.Ks)), float(p.Kdskin) * alb)
            bound = np.asarray(lights[0].color) * per
            assert np.isfinite(nat).all(), name
            assert (nat >= 0).all() and (nat <= bound[:, None, None] * (1 + 1e-6)).all(), name


# -- scope and fallbacks -------------------------------------------------------------------


def test_out_of_scope_inputs_run_the_jax_kernel(sphere32, sphere64, monkeypatch):
    """float64, a per-pixel parameter map, the hand adjoint: shade hands kernel="jax" to
    its compiled program (recorded here, not run: test_per_pixel_parameters_fall_back and
    test_unbuilt_extension_falls_back compare images)."""
    from jaxfur.model import _shading

    gb32, lights = sphere32
    gb64, _ = sphere64
    p = jaxfur.preset("tiger")
    pm = FurParams(Kd=jnp.full(gb32.shape, 0.8, jnp.float32))
    assert "float64" in _native.out_of_scope(gb64, p)
    assert "not 0-d" in _native.out_of_scope(gb32, pm)
    assert "adjoint" in _native.out_of_scope(gb32, p, adjoint="hand")
    vis64 = dataclasses.replace(gb32, visibility=jnp.ones((2, *gb32.shape), jnp.float64))
    assert "GBuffer.visibility is float64" in _native.out_of_scope(vis64, p)
    seen = []
    monkeypatch.setattr(_shading, "_shade", lambda *a: seen.append(a[-1]) or a[0].normal)
    monkeypatch.setattr(_shading, "shade_now", lambda *a: pytest.fail("native ran"))
    shade(gb64, p, lights, fu=0.5, kernel="native")
    shade(gb32, pm, lights, kernel="native")
    shade(gb32, p, lights, fu=0.5, kernel="native", adjoint="hand")
    assert seen == ["jax", "jax", "jax"]


@pytest.mark.extensive  # a JAX program of its own
def test_per_pixel_parameters_fall_back(sphere32):
    gb, lights = sphere32
    pm = FurParams(Kd=jnp.full(gb.shape, 0.8, jnp.float32))
    f = Features.of(gb, pm, len(lights))
    a = shade(gb, pm, lights, features=f, kernel="native")
    b = shade(gb, pm, lights, features=f)
    assert (np.asarray(a) == np.asarray(b)).all()


def test_unbuilt_extension_falls_back(monkeypatch, sphere32, sphere_programs):
    gb, lights = sphere32
    p = jaxfur.preset("dog")
    monkeypatch.setattr(_native, "_ext", None)
    monkeypatch.setattr(_native, "_loaded", True)
    assert not native_available() and not jaxfur.model.native_available()
    assert "not built" in _native.out_of_scope(gb, p)
    a = shade(gb, p, lights, fu=0.5, features=sphere_programs, kernel="native")
    b = shade(gb, p, lights, fu=0.5, features=sphere_programs)
    assert (np.asarray(a) == np.asarray(b)).all()


def test_bad_kernel_and_threads(sphere32, monkeypatch):
    gb, lights = sphere32
    with pytest.raises(ValueError, match="kernel = 'c'.*'jax' or 'native'"):
        shade(gb, FurParams(), lights, kernel="c")
    monkeypatch.setenv("JAXFUR_NATIVE_THREADS", "zero")
    with pytest.raises(ValueError, match="JAXFUR_NATIVE_THREADS = 'zero'"):
        shade(gb, FurParams(), lights, kernel="native")
    monkeypatch.setenv("JAXFUR_NATIVE_THREADS", "3")
    a = shade(gb, FurParams(), lights, kernel="native")
    monkeypatch.setenv("JAXFUR_NATIVE_THREADS", "1")
    b = shade(gb, FurParams(), lights, kernel="native")
    assert (np.asarray(a) == np.asarray(b)).all()  # pixels are independent of the split


def test_flag_bits_cover_every_feature():
    """_native.py's flag list names every boolean Features field (a new one must reach C)."""
    import dataclasses

    bools = {f.name for f in dataclasses.fields(Features) if f.type in ("bool", bool)}
    assert bools == set(_native._FLAG_BITS)
    assert len(FIELDS) + len(WET_FIELDS) + 1 == _native._N_PARAMS == 32
    assert FIELDS[-2:] == ("qK", "wview")  # P_QK, P_WVIEW
    # the last booleans (C's F_LOBE_K 1 << 18, F_VIEW_TERMINATOR 1 << 19), then F_GOLDMAN
    assert _native._FLAG_BITS[-4:] == ("second_lobe", "facet", "lobe_k", "view_terminator")
    assert _native._GOLDMAN_BIT == 1 << 20


# -- inside jit / vmap / grad ----------------------------------------------------------------


def _tiny():
    px = _pixels(12, seed=3, wetness=True, mask=True)
    gb = pixel_gbuffer(
        px["N"], px["T"], px["E"], dtype=jnp.float32, wetness=px["wetness"], mask=px["mask"]
    )
    return gb, _LIGHTS["2"]


def test_jit_and_vmap_equal_the_eager_kernel():
    gb, lights = _tiny()
    p = jaxfur.preset("tiger").astype(jnp.float32)
    # traced parameters take the general flags: the eager call is given the same ones
    f = Features.of(gb, p, len(lights)).general()
    eager = shade(gb, p, lights, fu=0.3, kernel="native", features=f)
    jitted = jax.jit(lambda q, fu: shade(gb, q, lights, fu=fu, kernel="native"))(p, 0.3)
    assert (np.asarray(jitted) == np.asarray(eager)).all()
    # a batch over fu and over the G-buffer's view vectors (expand_dims: per element)
    fus = jnp.asarray([0.0, 0.3, 1.0], jnp.float32)
    batched = jax.vmap(lambda fu: shade(gb, p, lights, fu=fu, kernel="native"))(fus)
    for i, fu in enumerate((0.0, 0.3, 1.0)):
        one = shade(gb, p, lights, fu=fu, kernel="native")
        assert (np.asarray(batched[i]) == np.asarray(one)).all()
    views = jnp.stack(
        [gb.view, gb.view[::-1] * jnp.asarray([1, 1, -1.0], jnp.float32)[:, None, None]]
    )

    def with_view(v, fu):
        return shade(
            jaxfur.GBuffer(gb.normal, gb.tangent, v, gb.albedo, gb.mask, gb.wetness),
            p, lights, fu=fu, kernel="native",
        )  # fmt: skip

    # nested: views batched outside, fu inside (unbatched operands reach C as size-1 axes)
    inner = jax.vmap(with_view, in_axes=(None, 0))
    nested = jax.jit(jax.vmap(inner, in_axes=(0, None)))(views, fus)
    assert nested.shape == (2, 3, 3, *gb.shape)
    for i in range(2):
        for k in range(3):
            assert (np.asarray(nested[i, k]) == np.asarray(with_view(views[i], fus[k]))).all()


def _grad_loss(q, fu, gb, lights, kernel):
    return (shade(gb, q, lights, fu=fu, kernel=kernel) ** 2).sum()


def test_derivatives_are_jaxs_by_construction():
    """Under grad and jvp the callback is not in the program: the tangent rule is JAX's
    derivative of the JAX kernel (traced only; the values: the extensive test below)."""
    gb, lights = _tiny()
    p = jaxfur.preset("tiger").astype(jnp.float32)
    g = jax.make_jaxpr(jax.grad(_grad_loss, argnums=(0, 1)), static_argnums=(4,))
    ours = "_host.<locals>.call"  # the native kernel's callback (not eqx.error_if's)
    assert ours not in str(g(p, jnp.float32(0.4), gb, lights, "native"))
    fwd = jax.make_jaxpr(lambda q: shade(gb, q, lights, fu=0.4, kernel="native"))
    assert ours in str(fwd(p))


@pytest.mark.extensive  # four derivative programs (~14 s here)
def test_grad_is_jaxs_gradient():
    gb, lights = _tiny()
    p = jaxfur.preset("tiger").astype(jnp.float32)
    grad = jax.grad(_grad_loss, argnums=(0, 1))
    g_nat = grad(p, jnp.float32(0.4), gb, lights, "native")
    g_jax = grad(p, jnp.float32(0.4), gb, lights, "jax")
    for a, b in zip(jax.tree_util.tree_leaves(g_nat), jax.tree_util.tree_leaves(g_jax)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    # forward mode too (a Levenberg-Marquardt Jacobian column)
    t = jax.tree_util.tree_map(jnp.ones_like, p)
    _, d_nat = jax.jvp(lambda q: shade(gb, q, lights, fu=0.4, kernel="native"), (p,), (t,))
    _, d_jax = jax.jvp(lambda q: shade(gb, q, lights, fu=0.4), (p,), (t,))
    np.testing.assert_allclose(np.asarray(d_nat), np.asarray(d_jax), rtol=1e-6, atol=1e-7)
