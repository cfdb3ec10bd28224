"""Parameter files with a fit's colour factors: the round trip and every bad "factors"."""

import json

import numpy as np
import pytest

import jaxfur
from jaxfur.io import InputError
from jaxfur.scene import ColourFactors, load_fit_params, load_params, load_scene


def _write(path, factors, params=None):
    d = (params or jaxfur.preset("tiger")).to_dict()
    if factors is not ...:
        d["factors"] = factors
    path.write_text(json.dumps(d))
    return path


def test_round_trip_of_params_and_factors(tmp_path):
    p = jaxfur.preset("dalmatian")
    f = ColourFactors((0.5, 0.8, 1.2), (1.1, 0.9, 0.7), (0.6, 1.5))
    path = _write(tmp_path / "p.json", f.to_dict(), p)
    wd, got = load_fit_params(path, "--params")
    assert got == f and got.source == f"--params {path}"
    assert wd.to_dict() == p.to_dict()
    # load_params: the fur alone (the factors checked and left out)
    assert load_params(path).to_dict() == p.to_dict()
    # each key alone; no "factors" at all: None; an empty object: no factor
    for key, v in (("albedo", [1, 2, 3]), ("skin", [0, 0, 0]), ("lights", [2.0])):
        _, got = load_fit_params(_write(tmp_path / "k.json", {key: v}))
        assert got.to_dict() == {key: [float(x) for x in v]}
    assert load_fit_params(_write(tmp_path / "n.json", ...))[1] is None
    assert load_fit_params(_write(tmp_path / "e.json", {}))[1] == ColourFactors()


BAD = [
    ([1, 2, 3], "factors = [1, 2, 3]: expected an object of albedo, skin and lights"),
    ({"hair": [1, 1, 1]}, "factors: unknown key(s) hair; keys: albedo, skin, lights"),
    ({"albedo": [1, 1]}, "factors.albedo = [1, 1]: expected [r, g, b] (3 numbers)"),
    ({"skin": [1, 1, 1, 1]}, "factors.skin = [1, 1, 1, 1]: expected [r, g, b]"),
    ({"albedo": 0.5}, "factors.albedo = 0.5: expected [r, g, b]"),
    ({"albedo": [[1, 1, 1]]}, "factors.albedo = [[1, 1, 1]]: expected [r, g, b]"),
    ({"albedo": ["1", 1, 1]}, "factors.albedo"),
    ({"albedo": [True, 1, 1]}, "factors.albedo"),
    ({"lights": []}, "factors.lights = []: expected a list of numbers, one per scene light"),
    ({"lights": 1.0}, "factors.lights = 1.0: expected a list of numbers"),
    ({"albedo": [float("nan"), 1, 1]}, "factors.albedo = [nan, 1, 1]: expected finite"),
    ({"skin": [float("inf"), 1, 1]}, "factors.skin = [inf, 1, 1]: expected finite"),
    ({"lights": [1e39]}, "factors.lights = [1e+39]: expected finite numbers (float32)"),
    ({"albedo": [0.5, -0.1, 1]}, "factors.albedo = [0.5, -0.1, 1]: expected factors >= 0"),
    ({"lights": [1, -2]}, "factors.lights = [1, -2]: expected factors >= 0"),
]


@pytest.mark.parametrize("factors,needle", BAD, ids=[n for _, n in BAD])
def test_bad_factors_name_the_file_and_the_key(tmp_path, factors, needle):
    path = _write(tmp_path / "bad.json", factors)
    for read in (load_fit_params, load_params):  # the fur-only reader checks them too
        with pytest.raises(InputError) as info:
            read(path, "--params")
        msg = str(info.value)
        assert msg.startswith(f"--params {path}: ") and needle in msg, msg


def test_other_top_level_keys_are_still_refused(tmp_path):
    d = jaxfur.preset("tiger").to_dict()
    d["factor"] = {}
    (tmp_path / "p.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match='exactly "dry" and "wet".*"factors"'):
        load_fit_params(tmp_path / "p.json")


def test_colour_factors_check_and_compose():
    with pytest.raises(ValueError, match="albedo"):
        ColourFactors(albedo=(1.0, 1.0))
    with pytest.raises(ValueError, match="finite values >= 0"):
        ColourFactors(lights=(1.0, -1.0))
    a = ColourFactors(albedo=(0.5, 2.0, 1.0), lights=(2.0, 1.0), source="s.json")
    b = ColourFactors(albedo=(4.0, 0.25, 3.0), skin=(0.5, 0.5, 0.5))
    c = a.then(b)  # hand products
    assert c.albedo == (2.0, 0.5, 3.0) and c.skin == (0.5, 0.5, 0.5) and c.lights == (2.0, 1.0)
    assert a.then(None) is a
    assert a.light_factors(2) == (2.0, 1.0) and b.light_factors(3) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="s.json: factors.lights gives 2 factor"):
        a.light_factors(3)


# -- [fur] params of a scene file: the factors dress the scene -------------------------------

SCENE = "[camera]\nwidth = 48\nheight = 36\n"


def test_scene_params_file_applies_its_factors(tmp_path):
    base = load_scene(_write_scene(tmp_path, "base.toml", ""))
    f = {"albedo": [0.5, 0.8, 1.2], "lights": [0.25, 2.0]}
    _write(tmp_path / "p.json", f)
    sc = load_scene(_write_scene(tmp_path, "s.toml", '[fur]\nparams = "p.json"\n'))
    assert sc.fur.to_dict() == jaxfur.preset("tiger").to_dict()
    k = np.array([0.5, 0.8, 1.2], np.float32)
    np.testing.assert_array_equal(sc.albedo, base.albedo * k)
    np.testing.assert_array_equal(sc.skin, base.albedo)  # the skin stays the plain albedo
    for li, l0, s in zip(sc.lights, base.lights, (0.25, 2.0)):
        np.testing.assert_allclose(np.asarray(li.color), np.asarray(l0.color) * s, rtol=1e-7)
    # an override (--params, a fit's start) replaces the file's fur and its factors
    wd = jaxfur.preset("dalmatian")
    sc2 = load_scene(tmp_path / "s.toml", fur=(wd, None))
    assert sc2.fur.to_dict() == wd.to_dict() and sc2.skin is None
    np.testing.assert_array_equal(sc2.albedo, base.albedo)


def test_scene_params_file_with_another_light_count(tmp_path):
    _write(tmp_path / "p.json", {"lights": [1.0, 1.0, 1.0]})
    path = _write_scene(tmp_path, "s.toml", '[fur]\nparams = "p.json"\n')
    with pytest.raises(InputError) as info:
        load_scene(path)
    msg = str(info.value)
    assert "s.toml" in msg and "[fur] params" in msg and "p.json" in msg, msg
    assert "factors.lights gives 3 factor(s) for a scene of 2 light(s)" in msg, msg


def _write_scene(tmp_path, name, extra):
    (tmp_path / name).write_text(SCENE + extra)
    return tmp_path / name
