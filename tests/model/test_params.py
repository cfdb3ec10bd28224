import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur import FIELDS, FurParams, WetDry

# SPEC 1 (revision 2), the dry column and the wet column (l +2 %, rb +20 %, Kd -30 %,
# Ks +30 %, p -27 %; Kdskin, jaxfur's extension of the wet fields, unchanged by default).
SPEC_DRY = dict(
    l=2.40,
    rb=0.30,
    rt=0.15,
    D=5.0,
    ni=10,
    Kd=1.0,
    Ks=0.15,
    p=10.0,
    rho_reflect=1.0,
    rho_transmit=0.02,
    rho_surface=0.5,
    wmin=-0.1,
    wmax=0.3,
    s=0.5,
    Kdskin=1.0,
    tint=0.0,  # jaxfur's extension (docs/model.md R29): 0 is the thesis' white lobe
    shift=0.0,  # jaxfur's extension (R30): 0 is the thesis' lobe
    Ks2=0.0,  # jaxfur's extension (R32): 0, no second lobe, is the thesis' model
    p2=80.0,  # (its exponent: what a strand reference's sharp white lobe fits near)
    q2=0.0,  # jaxfur's extension (R34): 0, every facet alike, is R32's lobe
    qK=0.0,  # jaxfur's extension (R35): 0 is the thesis' lobe
    wview=0.0,  # jaxfur's extension (R36): 0 is the thesis' surface shadow
)
SPEC_WET = dict(SPEC_DRY, l=2.448, rb=0.36, Kd=0.70, Ks=0.195, p=7.3)


def test_defaults_are_the_spec_dry_column():
    p = FurParams()
    for name, value in SPEC_DRY.items():
        assert float(getattr(p, name)) == pytest.approx(value), name
    assert p.specular == "mirror"  # SPEC 1 revision 2


def test_wetdry_default_is_the_spec_columns():
    wd = WetDry.default()
    for name in FIELDS:
        assert float(getattr(wd.dry, name)) == pytest.approx(SPEC_DRY[name]), name
        assert float(getattr(wd.wet, name)) == pytest.approx(SPEC_WET[name]), name
    # the SPEC's percentages
    assert float(wd.wet.l) / float(wd.dry.l) == pytest.approx(1.02)
    assert float(wd.wet.rb) / float(wd.dry.rb) == pytest.approx(1.20)


@pytest.mark.parametrize("fu", [0.0, 0.25, 0.5, 1.0])
def test_wetness_function_3_20(fu):
    p = WetDry.default().at(fu)
    for name in FIELDS:
        expect = SPEC_DRY[name] + fu * (SPEC_WET[name] - SPEC_DRY[name])
        assert float(getattr(p, name)) == pytest.approx(expect), name
    # hand value: Kd at half wetness is (1.0 + 0.7) / 2
    if fu == 0.5:
        assert float(p.Kd) == pytest.approx(0.85)


def test_at_is_differentiable_and_traceable():
    wd = WetDry.default()
    d = jax.grad(lambda fu: wd.at(fu).p)(0.3)
    assert float(d) == pytest.approx(7.3 - 10.0)
    jitted = jax.jit(lambda fu: wd.at(fu).Ks)
    assert float(jitted(1.0)) == pytest.approx(0.195)


@pytest.mark.parametrize(
    "field,value",
    [
        ("l", -1.0),
        ("rb", 0.0),
        ("rt", -0.01),
        ("D", -5.0),
        ("ni", 0.5),
        ("Kd", -0.1),
        ("Ks", -1e-3),
        ("p", 0.0),
        ("rho_reflect", 1.5),
        ("rho_transmit", -0.1),
        ("rho_surface", 2.0),
        ("wmin", -1.5),
        ("wmax", 1.2),
        ("s", 1.1),
        ("Kdskin", -1.0),
        ("tint", -0.1),
        ("tint", 1.5),
        ("shift", -1.5),
        ("l", math.nan),
        ("Ks", math.inf),
        ("D", math.nan),
    ],
)
def test_out_of_range_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"FurParams.{field}") as info:
        FurParams(**{field: value})
    assert "allowed" in str(info.value)


@pytest.mark.parametrize(
    "kw,fields",
    [
        (dict(rt=0.35), ("rt", "rb")),
        (dict(l=0.02), ("rb", "l")),
        (dict(wmin=0.5, wmax=0.2), ("wmin", "wmax")),
    ],
)
def test_order_constraints(kw, fields):
    with pytest.raises(ValueError) as info:
        FurParams(**kw)
    for f in fields:
        assert f"FurParams.{f}" in str(info.value)


def test_ni_inf_and_equal_shadow_bounds_are_allowed():
    p = FurParams(ni=math.inf, wmin=0.2, wmax=0.2)
    assert math.isinf(float(p.ni))


def test_bad_specular_convention():
    with pytest.raises(ValueError, match="specular"):
        FurParams(specular="phong")


def test_per_pixel_fields_validate_every_pixel():
    Ks = np.full((4, 4), 0.1)
    Ks[2, 3] = -0.5
    with pytest.raises(ValueError, match="FurParams.Ks = -0.5"):
        FurParams(Ks=Ks)


def test_traced_values_are_not_inspected():
    # inside jit, construction must not try to read values
    f = jax.jit(lambda ks: FurParams(Ks=ks).Ks * 2)
    assert float(f(0.3)) == pytest.approx(0.6)


@pytest.mark.parametrize("fu", [-0.01, 1.01, math.nan, math.inf])
def test_fu_outside_unit_interval(fu):
    with pytest.raises(ValueError, match="outside \\[0, 1\\]"):
        WetDry.default().at(fu)


def test_fu_outside_unit_interval_inside_jit():
    f = jax.jit(lambda fu: WetDry.default().at(fu).Kd)
    with pytest.raises(Exception, match="outside"):
        f(1.5).block_until_ready()


def test_wet_must_share_the_shared_fields():
    dry = FurParams()
    with pytest.raises(ValueError, match="field D differs"):
        WetDry(dry, dry.replace(D=6.0))
    WetDry(dry, dry.replace(Ks=0.3))  # a wet-varying field may differ


def test_replace_rejects_unknown_field():
    with pytest.raises(ValueError, match="no field"):
        FurParams().replace(Kx=1.0)


def test_json_round_trip(tmp_path):
    wd = jaxfur.preset("tiger").astype(jnp.float64)
    wd = WetDry(wd.dry.replace(ni=math.inf), wd.wet.replace(ni=math.inf))
    path = tmp_path / "params.json"
    wd.save(path)
    back = WetDry.load(path)
    for name in FIELDS:
        assert float(getattr(back.dry, name)) == float(getattr(wd.dry, name))
        assert float(getattr(back.wet, name)) == float(getattr(wd.wet, name))
    assert list(tmp_path.iterdir()) == [path]  # no temporary left behind


@pytest.mark.parametrize(
    "text,match",
    [
        ("{", "not valid JSON"),
        ('{"dry": {}}', "exactly 'dry' and 'wet'"),
        ('{"dry": {"Kx": 1}, "wet": {}}', "unknown field.*Kx"),
        ('{"dry": {"Ks": -1}, "wet": {}}', "FurParams.Ks"),
    ],
)
def test_load_errors_name_the_file(tmp_path, text, match):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        WetDry.load(path)
    assert "bad.json" in str(info.value)


def test_load_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        WetDry.load(tmp_path / "nope.json")


# Thesis chapter 4: every preset's wet column is its dry column by the SPEC ratios (l +2 %,
# rb +20 %, Kd -30 %, Ks +30 %, p -27 %), except where a table or figure prints a value:
# Table 4.3 (dog 0.17 -> 0.22, tiger 0.25 -> 0.33) and Fig. 4.5 (black, wet Ks = 0.4).
# Values by hand.
PRESET_DRY = {
    "brown_dachshund": {},
    "black_dachshund": {},
    "black_wet_dachshund": {},
    "basset": {},
    "dalmatian": {"rho_reflect": 0.5, "rho_transmit": 0.5},  # Fig. 3.4 / 4.7(b)
    "dog": {"Ks": 0.17},
    "tiger": {"Ks": 0.25},
}
PRESET_WET = {
    "brown_dachshund": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.195, p=7.3),
    "black_dachshund": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.195, p=7.3),
    "black_wet_dachshund": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.4, p=7.3),
    "basset": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.195, p=7.3),
    "dalmatian": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.195, p=7.3),
    "dog": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.22, p=7.3),
    "tiger": dict(l=2.448, rb=0.36, Kd=0.70, Ks=0.33, p=7.3),
}


@pytest.mark.parametrize("name", list(jaxfur.PRESETS))
def test_presets(name):
    assert set(PRESET_DRY) == set(jaxfur.PRESETS)
    wd = jaxfur.preset(name).astype(jnp.float64)
    dry = SPEC_DRY | PRESET_DRY[name]
    wet = dry | PRESET_WET[name]
    for field in FIELDS:
        assert float(getattr(wd.dry, field)) == pytest.approx(dry[field], rel=1e-7), field
        assert float(getattr(wd.wet, field)) == pytest.approx(wet[field], rel=1e-7), field
    assert wd.dry.specular == wd.wet.specular == "mirror"
    # the thesis' order l > rb >= rt (3.1.2) holds at every wetness
    for fu in (0.0, 1.0):
        p = wd.at(fu)
        assert float(p.l) > float(p.rb) >= float(p.rt)


def test_from_dry_derives_the_wet_column_and_keeps_table_values():
    wd = WetDry.from_dry(Kd=0.5, l=3.0, wet={"Ks": 0.3}, specular="goldman")
    assert float(wd.wet.Kd) == pytest.approx(0.35) and float(wd.wet.l) == pytest.approx(3.06)
    assert float(wd.wet.Ks) == pytest.approx(0.3) and wd.wet.specular == "goldman"
    assert float(wd.wet.Kdskin) == float(wd.dry.Kdskin) == 1.0
    with pytest.raises(ValueError, match="D"):
        WetDry.from_dry(wet={"D": 6.0})  # a shared field has no wet value


def test_kdskin_is_a_wet_field():
    """Wet skin may darken (jaxfur's extension of 3.20): Kdskin is interpolated, and a WetDry
    may differ in it."""
    assert "Kdskin" in jaxfur.WET_FIELDS
    wd = WetDry(FurParams(), FurParams(Kdskin=0.6))
    assert float(wd.at(0.5).Kdskin) == pytest.approx(0.8)


def test_unknown_preset_lists_names():
    with pytest.raises(ValueError, match="tiger"):
        jaxfur.preset("wolf")


def test_saved_files_follow_the_umask(tmp_path):
    import os
    import stat

    path = tmp_path / "p.json"
    WetDry.default().save(path)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask
