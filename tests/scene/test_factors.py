"""Colour factors on a scene (before the G-buffer pass) and on a G-buffer (after it, as
``fitted_inputs`` renders a fit): hand values, and the two paths against each other."""

import numpy as np
import pytest
from conftest import pixel_gbuffer

import jaxfur
from jaxfur.fitting import FitResult
from jaxfur.fitting._fit import fitted_inputs, result_factors
from jaxfur.render import scene_gbuffer
from jaxfur.scene import ColourFactors, apply_factors, factor_gbuffer, load_scene

K_ALB = (0.5, 0.8, 1.2)
K_SKIN = (1.1, 0.9, 0.7)
K_LIGHTS = (0.6, 1.5)


def test_factor_gbuffer_hand_values():
    gb = pixel_gbuffer([[0, 0, 1]], [[1, 0, 0]], [[0, 0, 1]], albedo=(0.5, 0.3, 0.2))
    lights = (jaxfur.Light((0, 0, 1), (1.0, 0.5, 0.25)), jaxfur.Light((1, 0, 0)))
    f = ColourFactors(K_ALB, K_SKIN, K_LIGHTS)
    g2, l2 = factor_gbuffer(gb, lights, f)
    np.testing.assert_allclose(np.asarray(g2.albedo)[:, 0, 0], [0.25, 0.24, 0.24], rtol=1e-15)
    # no skin colour of its own: the skin is the (unscaled) albedo times the skin factor
    np.testing.assert_allclose(np.asarray(g2.skin)[:, 0, 0], [0.55, 0.27, 0.14], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(l2[0].color), [0.6, 0.3, 0.15], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(l2[1].color), [1.5, 1.5, 1.5], rtol=1e-15)
    # an albedo factor alone keeps the skin at the unscaled albedo
    g3, _ = factor_gbuffer(gb, lights, ColourFactors(albedo=K_ALB))
    np.testing.assert_allclose(np.asarray(g3.skin)[:, 0, 0], [0.5, 0.3, 0.2], rtol=1e-15)
    # a skin colour of its own takes the skin factor
    gs = pixel_gbuffer(
        [[0, 0, 1]], [[1, 0, 0]], [[0, 0, 1]], albedo=(0.5, 0.3, 0.2), skin=[[0.2, 0.4, 0.6]]
    )
    g4, _ = factor_gbuffer(gs, lights, f)
    np.testing.assert_allclose(np.asarray(g4.skin)[:, 0, 0], [0.22, 0.36, 0.42], rtol=1e-15)
    assert factor_gbuffer(gb, lights, None) == (gb, lights)
    with pytest.raises(ValueError, match="gives 2 factor"):
        factor_gbuffer(gb, lights[:1], f)


@pytest.mark.parametrize("skin", ["", "[mesh]\nskin = [0.2, 0.1, 0.05]\n"], ids=["no-skin", "skin"])
def test_scene_and_gbuffer_paths_agree(tmp_path, skin):
    """Textures are filtered linearly: scaling the scene's texture before the G-buffer pass
    gives the G-buffer scaled after it (to float32 rounding), and the same image."""
    (tmp_path / "s.toml").write_text("[camera]\nwidth = 48\nheight = 36\n" + skin)
    sc = load_scene(tmp_path / "s.toml")
    f = ColourFactors(K_ALB, K_SKIN, K_LIGHTS)
    before = apply_factors(sc, f)
    assert sc.albedo is not before.albedo and before.skin is not None  # sc is unchanged
    g_scene = scene_gbuffer(before)
    g_buf, l_buf = factor_gbuffer(scene_gbuffer(sc), sc.lights, f)
    for name in ("albedo", "skin"):
        a, b = np.asarray(getattr(g_scene, name)), np.asarray(getattr(g_buf, name))
        # float32 rounding of one product either side: 2.5 ulp (measured 1.8e-7 relative)
        np.testing.assert_allclose(a, b, rtol=3e-7, atol=1e-12)
    for x, y in zip(before.lights, l_buf):
        np.testing.assert_array_equal(np.asarray(x.color), np.asarray(y.color))
    fur = jaxfur.preset("tiger")
    i_scene = np.asarray(jaxfur.shade(g_scene, fur, before.lights, fu=0.5))
    i_buf = np.asarray(jaxfur.shade(g_buf, fur, l_buf, fu=0.5))
    plain = np.asarray(jaxfur.shade(scene_gbuffer(sc), fur, sc.lights, fu=0.5))
    np.testing.assert_allclose(i_scene, i_buf, atol=1e-6)  # promised
    assert np.abs(i_scene - i_buf).max() <= 5e-8  # regression bound (measured 7.5e-9)
    assert np.abs(i_scene - plain).max() > 0.05  # the factors show


def _result(factors):
    return FitResult(
        jaxfur.WetDry.default(), 0.0, 0, True, "", 0.0, 0.0, {}, {}, [], factors=factors
    )


def test_fitted_inputs_follow_the_scene_rule():
    gb = pixel_gbuffer([[0, 0, 1]], [[1, 0, 0]], [[0, 0, 1]], albedo=(0.5, 0.3, 0.2))
    lights = (jaxfur.Light((0, 0, 1)), jaxfur.Light((1, 0, 0), (0.5, 0.5, 0.5)))
    res = _result({"albedo": list(K_ALB), "light[1]": 3.0})
    f = result_factors(res, 2)
    assert f == ColourFactors(albedo=K_ALB, lights=(1.0, 3.0))
    g2, l2 = fitted_inputs(gb, lights, res)
    np.testing.assert_allclose(np.asarray(g2.albedo)[:, 0, 0], [0.25, 0.24, 0.24], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(g2.skin)[:, 0, 0], [0.5, 0.3, 0.2], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(l2[1].color), [1.5, 1.5, 1.5], rtol=1e-15)
    assert result_factors(_result({}), 2) is None
    # a failed solve's non-finite factor reads as its start, 1
    assert result_factors(_result({"skin": [np.nan, 2.0, 1.0]}), 2).skin == (1.0, 2.0, 1.0)
