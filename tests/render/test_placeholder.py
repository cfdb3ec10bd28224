"""A scene loaded without its slow parts baked (``load_scene(bake=False)``) and its
``placeholder_gbuffer``: the same camera, lights, fur and layout as the baked scene and its
rendered G-buffer, made without baking a texture or a map, or rendering."""

import jax
import numpy as np
import pytest

from jaxfur.render import placeholder_gbuffer, scene_gbuffer
from jaxfur.scene import _builtin, _file
from jaxfur.scene._file import load_scene

SIZE = "[camera]\nwidth = 24\nheight = 18\n"
BAND = '[mesh]\npath = "band.obj"\n'


def _band(path):
    """An open band without UVs (20 x 6 vertices)."""
    th, ph = np.meshgrid(np.linspace(0.5, np.pi - 0.5, 6), np.linspace(0, 2 * np.pi, 20))
    v = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1)
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v.reshape(-1, 3)]
    for i in range(19):
        for j in range(5):
            a, b = i * 6 + j + 1, (i + 1) * 6 + j + 1
            lines += [f"f {a} {a + 1} {b + 1}", f"f {a} {b + 1} {b}"]
    path.write_text("\n".join(lines) + "\n")


SCENES = {
    "default": SIZE,  # the built-in dog: breed texture, flow tangent map, rain map
    "sun, skin": '[mesh]\ndrying_map = "sun"\nskin = [0.4, 0.3, 0.2]\n' + SIZE,
    "combs, no wetness map": '[mesh]\ntangent_map = "combs"\nwetness_map = "height"\n' + SIZE,
    "file, per-vertex maps": BAND + 'wetness_map = "rain"\ndrying_map = "sun"\n' + SIZE,
    "file, nothing": BAND + SIZE + '[fur]\npreset = "tiger"\n',
}


def _layout(gb):
    leaves, tree = jax.tree_util.tree_flatten(gb)
    return tree, [(x.shape, x.dtype) for x in leaves]


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("placeholder")
    _band(d / "band.obj")
    for i, text in enumerate(SCENES.values()):
        (d / f"s{i}.toml").write_text(text)
    return d


@pytest.mark.parametrize("i", range(len(SCENES)), ids=list(SCENES))
def test_the_planned_scene_and_its_gbuffer_have_the_real_layout(scene_files, i):
    path = scene_files / f"s{i}.toml"
    real, planned = load_scene(path), load_scene(path, bake=False)
    assert planned.camera == real.camera and planned.fu == real.fu
    assert planned.lights == real.lights
    assert jax.tree_util.tree_all(
        jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), planned.fur, real.fur)
    )
    for name in ("albedo", "skin", "tangent_map", "wetness_map", "drying_map"):
        a, b = getattr(planned, name), getattr(real, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert np.shape(a) == np.shape(b) and np.asarray(a).dtype == np.asarray(b).dtype
    gb = placeholder_gbuffer(planned)
    assert _layout(gb) == _layout(scene_gbuffer(real))
    assert bool(np.asarray(gb.mask).all())  # every pixel covered: nothing left out


def test_a_planned_scene_bakes_nothing(scene_files, monkeypatch):
    def baked(*a, **k):
        raise AssertionError("baked")

    for name in ("builtin_albedo", "builtin_tangent_map", "vertex_map"):
        monkeypatch.setattr(_file, name, baked)
    for i in range(len(SCENES)):
        load_scene(scene_files / f"s{i}.toml", bake=False)
    with pytest.raises(AssertionError, match="baked"):
        load_scene(scene_files / "s0.toml")


def test_a_planned_scene_checks_the_breed(tmp_path):
    (tmp_path / "s.toml").write_text('[mesh]\nalbedo = "tiger"\n' + SIZE)
    assert load_scene(tmp_path / "s.toml", bake=False).albedo.shape == (
        _builtin.ATLAS_SIZE,
        _builtin.ATLAS_SIZE,
        3,
    )
    with pytest.raises(ValueError, match="unknown breed texture 'zebra'"):
        _builtin.atlas_placeholder("zebra")
