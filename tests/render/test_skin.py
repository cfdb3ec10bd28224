"""A skin colour of its own (``[mesh] skin``, SPEC 3 and 3.16; issue 11's first unknown):
from the scene file through the G-buffer pass to both GL paths and to JAX."""

import dataclasses

import numpy as np
import pytest
from conftest import small_default_scene
from PIL import Image
from reference import shade_pixel

import jaxfur
from jaxfur.cli import main
from jaxfur.gl import ForwardRenderer, RealtimeRenderer
from jaxfur.render import parity, scene_gbuffer
from jaxfur.scene import load_scene

BOUND = 1e-4  # the parity contract (test_glsl_parity.py), with its regression bound
REGRESSION = 2e-6
SKIN = (0.9, 0.1, 0.6)  # far from every breed albedo, so a skin that is ignored shows


@pytest.fixture(scope="module")
def dog():
    """The built-in dog, 48x36, with a uniform magenta skin and a thin coat (more skin)."""
    sc = small_default_scene(48, 36)
    return dataclasses.replace(sc, skin=np.asarray(SKIN, np.float32))


def test_scene_file_keys(tmp_path):
    Image.fromarray(np.full((4, 4, 3), 255, np.uint8)).save(tmp_path / "white.png")
    (tmp_path / "a.toml").write_text("[mesh]\nskin = [0.9, 0.1, 0.6]\n")
    assert np.array_equal(load_scene(tmp_path / "a.toml").skin, np.float32(SKIN))
    (tmp_path / "b.toml").write_text('[mesh]\nskin = "white.png"\n')
    img = load_scene(tmp_path / "b.toml").skin
    assert img.shape == (4, 4, 3) and np.allclose(img, 1.0)  # sRGB 255 is linear 1
    assert load_scene(None).skin is None  # default: the albedo (SPEC 3)


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("[2.0, 0.1, 0.6]", "[mesh] skin"),  # a linear colour in [0, 1]
        ("[0.5, 0.5]", "[mesh] skin"),
        ("5", "[mesh] skin"),
        ('"nothere.png"', "nothere.png"),
    ],
)
def test_bad_skin_values_exit_2_naming_the_key(tmp_path, capsys, value, says):
    (tmp_path / "s.toml").write_text(f"[mesh]\nskin = {value}\n[camera]\nwidth = 8\nheight = 6\n")
    out = tmp_path / "o.png"
    assert main(["render", "--scene", str(tmp_path / "s.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err
    assert not out.exists()


def test_the_gbuffer_carries_the_skin(dog):
    gb = scene_gbuffer(dog)
    m = np.asarray(gb.mask)
    assert m.sum() > 100
    skin = np.asarray(gb.skin)
    # a constant texture samples to the constant (bilinear weights sum to 1)
    want = np.broadcast_to(np.float32(SKIN)[:, None], (3, m.sum()))
    np.testing.assert_allclose(skin[:, m], want, rtol=0, atol=1e-6)
    assert jaxfur.Features.of(gb, dog.fur, len(dog.lights)).skin


def test_jax_image_is_the_float64_reference_with_that_skin(dog):
    """Independently of both kernels: tests/reference.py on pixels of the G-buffer (the
    mesh's combed tangents here: the reference takes T as it is, not from a tangent map)."""
    gb = scene_gbuffer(dataclasses.replace(dog, tangent_map=None))
    fur = dog.fur.at(0.0)
    img = np.asarray(jaxfur.shade(gb, fur, dog.lights), np.float64)
    P = {k: float(getattr(fur, k)) for k in jaxfur.FIELDS}
    lights = [(np.asarray(l.direction, float), np.asarray(l.color, float)) for l in dog.lights]
    ys, xs = np.nonzero(np.asarray(gb.mask))
    worst = 0.0
    for i in np.linspace(0, len(ys) - 1, 12).astype(int):
        y, x = ys[i], xs[i]
        at = lambda a, y=y, x=x: [float(v) for v in np.asarray(a)[:, y, x]]  # noqa: E731
        ref = shade_pixel(
            at(gb.normal), at(gb.tangent), at(gb.view), at(gb.albedo), P, lights,
            skin=at(gb.skin), specular=fur.specular,
        )  # fmt: skip
        worst = max(worst, np.abs(img[:, y, x] - ref).max())
    assert worst <= 1e-5  # float32 G-buffer vectors, shaded in float32
    # and the skin is seen: the same pixels with the albedo as skin differ
    plain = np.asarray(jaxfur.shade(dataclasses.replace(gb, skin=None), fur, dog.lights))
    assert np.abs(plain - img)[:, np.asarray(gb.mask)].max() > 1e-3


@pytest.mark.parametrize("fu", [0.0, 1.0])
def test_parity_both_gl_paths(dog, fu):
    res = parity(dog, fu=fu)
    assert res["max_abs_error"] <= BOUND and res["frac_over_1e-4"] == 0.0, res
    assert res["max_abs_error"] <= REGRESSION, res
    with ForwardRenderer(dog) as f, RealtimeRenderer(dog) as g:
        f.set_fu(fu)
        g.set_fu(fu)
        f.draw()
        g.draw()
        mask = np.asarray(g.gpass.read().mask)
        err = np.abs(f.read_samples() - g.read_samples())[:, mask].max()
    assert err <= REGRESSION
