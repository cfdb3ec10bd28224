"""Parity of the GLSL renderer with JAX on the GL G-buffer of the default animal."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import small_default_scene
from PIL import Image

import jaxfur
from jaxfur.render import parity, render_scene
from jaxfur.render._render import downsample
from jaxfur.scene import load_scene

BOUND = 1e-4  # the contract: max abs error over the covered samples
# A regression bound beside it: measured <= 9e-8 on every preset here (llvmpipe).
REGRESSION = 2e-6


def check(res: dict) -> None:
    assert res["max_abs_error"] <= BOUND and res["frac_over_1e-4"] == 0.0, res
    assert res["max_abs_error"] <= REGRESSION, res


@pytest.fixture(scope="module")
def dog():
    """The default scene (wetness map "height"); tests use copies (dataclasses.replace).
    At the fitting tests' 48x36 (conftest's tiger_fit_problem): the programs of the same
    kind (size, terms) are compiled once in a run."""
    return small_default_scene(48, 36)


@pytest.mark.parametrize("fu", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("name", list(jaxfur.PRESETS))
def test_parity_presets(dog, name, fu):
    """Every preset at fu 0, 0.5, 1 with the default scene's wetness map, wetting and
    drying (the default drying map: the inverted wetness map)."""
    sc = dataclasses.replace(dog, fur=jaxfur.preset(name))
    check(parity(sc, fu=fu))
    check(parity(sc, fu=fu, drying=True))


@pytest.mark.parametrize("drying", [False, True])
def test_parity_maps(tmp_path, drying):
    rng = np.random.default_rng(0)
    tm = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    Image.fromarray(tm).save(tmp_path / "tm.png")
    Image.fromarray(rng.integers(0, 256, (32, 32), dtype=np.uint8)).save(tmp_path / "dry.png")
    (tmp_path / "s.toml").write_text(
        '[mesh]\nalbedo = "basset"\ntangent_map = "tm.png"\nwetness_map = "height"\n'
        'drying_map = "dry.png"\n'
        "[camera]\nwidth = 48\nheight = 36\n[fur]\npreset = 'basset'\n"
    )
    sc = load_scene(tmp_path / "s.toml")
    check(parity(sc, fu=0.4, drying=drying))


@pytest.mark.parametrize(
    "params",
    [
        dict(ni=math.inf),
        dict(Ks=0.0, Kd=0.0),
        dict(p=1e4),
        dict(p=1e-3),
        dict(D=1e3, ni=1.0),
        dict(wmin=0.2, wmax=0.2),
        dict(rho_surface=0.0, s=0.0),
        dict(specular="goldman"),
    ],
)
def test_parity_extremes(dog, params):
    base = jaxfur.WetDry.default()
    fur = jaxfur.WetDry(base.dry.replace(**params), base.wet.replace(**params))
    sc = dataclasses.replace(dog, fur=fur)
    check(parity(sc, fu=0.5))


def test_ssaa_is_the_box_filter_of_the_big_image(dog):
    dog = dataclasses.replace(dog, fur=jaxfur.preset("tiger"))
    a = render_scene(dog, "jax", fu=0.3, ssaa=2)
    big = dataclasses.replace(dog, camera=dataclasses.replace(dog.camera, width=96, height=72))
    b = downsample(render_scene(big, "jax", fu=0.3), 2)
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert a.shape == (3, 36, 48)
    with pytest.raises(ValueError, match="ssaa"):
        render_scene(dog, "jax", ssaa=3)


def test_backends_agree_after_ssaa(dog):
    dog = dataclasses.replace(dog, fur=jaxfur.preset("dalmatian"))
    np.testing.assert_allclose(
        render_scene(dog, "jax", ssaa=2), render_scene(dog, "gl", ssaa=2), atol=BOUND
    )


def test_wet_default_is_darker(dog):
    dog = dataclasses.replace(dog, fur=jaxfur.preset("brown_dachshund"))
    dry, wet = render_scene(dog, "gl", fu=0.0), render_scene(dog, "gl", fu=1.0)
    assert wet.sum() < dry.sum()


def test_analytic_rays_are_the_rasterisers_pixels():
    """One look-at camera: Camera.rays() (the analytic scenes) pass through the pixel
    centres that view_proj (the G-buffer pass) maps them to, row 0 at the top."""
    cam = jaxfur.Camera(eye=(1.0, 2.0, 3.0), target=(0.2, 0.1, -0.3), fov_y=40.0, width=7, height=5)
    d = cam.rays()
    p = np.asarray(cam.eye)[:, None, None] + 2.0 * d
    clip = np.einsum("ij,jhw->ihw", cam.view_proj(), np.concatenate([p, np.ones((1, 5, 7))]))
    ndc = clip[:2] / clip[3]
    col = (ndc[0] + 1) / 2 * 7 - 0.5
    row = (1 - ndc[1]) / 2 * 5 - 0.5
    rows, cols = np.mgrid[0:5, 0:7]
    np.testing.assert_allclose(col, cols, atol=1e-9)
    np.testing.assert_allclose(row, rows, atol=1e-9)
