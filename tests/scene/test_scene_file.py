import numpy as np
import pytest
from PIL import Image

import jaxfur
from jaxfur.io import InputError
from jaxfur.scene import MeshError, SceneError, load_mesh, load_scene

FULL = """
[mesh]
builtin = "dachshund"
albedo = "tiger"
wetness_map = "height"

[camera]
eye = [2.5, 1.5, 3.7]
target = [0.25, 0.55, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 30.0
width = 64
height = 48

[[lights]]
direction = [0.4, 0.8, 0.6]
color = [1.0, 0.95, 0.9]

[[lights]]
direction = [-0.8, 0.3, -0.5]
color = [0.3, 0.3, 0.4]

[fur]
preset = "tiger"
fu = 0.25
lift = 0.2
"""


def test_empty_scene_is_the_default_dog(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("")
    sc = load_scene(p)
    assert sc.mesh.positions.shape[1] == 3 and sc.wetness_map is not None and len(sc.lights) == 2
    assert (
        float(sc.fur.dry.rho_transmit) == pytest.approx(0.02) and sc.fu == 0.5
    )  # the half-wet brown dog
    assert sc.albedo.shape == (512, 512, 3)


def test_full_scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(FULL)
    sc = load_scene(p)
    assert (sc.camera.width, sc.camera.height) == (64, 48)
    assert sc.fu == 0.25 and sc.lift == 0.2 and len(sc.lights) == 2
    assert float(sc.fur.wet.Ks) == pytest.approx(0.33)


@pytest.mark.parametrize(
    "text,match",
    [
        ("[mesh]\ncolour = 1\n", "\\[mesh\\]: unknown key\\(s\\) colour; allowed: albedo"),
        ("[render]\nx = 1\n", "unknown section.*render"),
        ("[fur]\nfu = 1.5\n", "\\[fur\\] fu = 1.5: expected a number in \\[0, 1\\]"),
        ("[fur]\npreset = 'wolf'\n", 'preset = "wolf": expected one of "brown_dachshund"'),
        ("[camera]\nfov_y = 0\n", "fov_y"),
        ("[camera]\neye = [1, 2]\n", "eye = \\[1, 2\\]: expected a list of 3 finite numbers"),
        ("[[lights]]\ncolor = [1, 1, 1]\n", "needs a direction"),
        ("[[lights]]\ndirection = [0, 0, 0]\n", "lights\\[0\\].direction = .*not all zero"),
        ("[mesh]\nalbedo = 'missing.png'\n", "\\[mesh\\] albedo .*missing.png: file not found"),
        ("[mesh]\npath = 'nope.obj'\n", "\\[mesh\\] path .*nope.obj: file not found"),
        # a named map mistyped reads as a file name: the message lists the names
        (
            "[mesh]\ntangent_map = 'comb'\n",
            "\\[mesh\\] tangent_map \\(a file, or one of: flow, combs\\) .*comb: file not found",
        ),
        ("x = [", "not valid TOML"),
    ],
)
def test_bad_scenes_name_file_and_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_scene(p)
    assert "bad.toml" in str(info.value) or "nope.obj" in str(info.value)


def _write_obj(path, with_uv=True, degenerate=False):
    v = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 1 1 0"]
    if degenerate:
        v = ["v 0 0 0", "v 1 0 0", "v 2 0 0"]
        f = ["f 1 2 3"]
    else:
        f = ["f 1/1 2/2 3/3", "f 2/2 4/4 3/3"] if with_uv else ["f 1 2 3", "f 2 4 3"]
    vt = ["vt 0 0", "vt 1 0", "vt 0 1", "vt 1 1"] if with_uv and not degenerate else []
    path.write_text("\n".join(v + vt + f) + "\n")


def test_obj_mesh_with_texture_and_maps(tmp_path):
    _write_obj(tmp_path / "quad.obj")
    Image.fromarray(np.full((5, 7, 3), 180, np.uint8)).save(tmp_path / "fur.png")  # odd size
    Image.fromarray(np.full((4, 4), 100, np.uint8)).save(tmp_path / "wet.png")
    (tmp_path / "s.toml").write_text(
        '[mesh]\npath = "quad.obj"\nalbedo = "fur.png"\nwetness_map = "wet.png"\n'
        "[camera]\neye = [0.5, 0.5, 2.0]\ntarget = [0.5, 0.5, 0.0]\nwidth = 16\nheight = 16\n"
        "[fur]\ncomb = [0, -1, 0]\n"
    )
    sc = load_scene(tmp_path / "s.toml")
    assert sc.albedo.shape == (5, 7, 3)
    assert sc.albedo[0, 0, 0] == pytest.approx(((180 / 255 + 0.055) / 1.055) ** 2.4)  # sRGB decoded
    assert sc.wetness_map[0, 0] == pytest.approx(100 / 255)  # data: not decoded
    img = jaxfur.render_scene(sc, "gl")
    assert img.shape == (3, 16, 16) and img[:, 8, 8].sum() > 0


def test_mesh_errors(tmp_path):
    _write_obj(tmp_path / "nouv.obj", with_uv=False)
    (tmp_path / "s.toml").write_text('[mesh]\npath = "nouv.obj"\nalbedo = "a.png"\n')
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(tmp_path / "a.png")
    with pytest.raises(MeshError, match="no UV coordinates"):
        load_scene(tmp_path / "s.toml")
    m = load_mesh(tmp_path / "nouv.obj")  # without maps: a procedural mapping
    assert m.uvs.shape == (4, 2) and m.uvs.min() >= 0 and m.uvs.max() <= 1
    _write_obj(tmp_path / "degen.obj", degenerate=True)
    with pytest.raises(MeshError, match="degenerate"):
        load_mesh(tmp_path / "degen.obj")
    (tmp_path / "garbage.obj").write_bytes(b"\x00\x01 not a mesh")
    with pytest.raises(MeshError, match="garbage.obj"):
        load_mesh(tmp_path / "garbage.obj")


def test_bad_images(tmp_path):
    (tmp_path / "broken.png").write_bytes(b"not a png")
    Image.fromarray(np.full((4, 4, 3), 128, np.uint8)).save(tmp_path / "grey.png")
    Image.fromarray(np.full((4, 4), 40000, np.uint16)).save(tmp_path / "w16.png")
    Image.fromarray(np.zeros((4, 4), np.uint8)).convert("P").save(tmp_path / "pal.png")
    with pytest.raises(InputError, match="broken.png: cannot read image"):
        load_scene(_scene(tmp_path, 'albedo = "broken.png"'))
    with pytest.raises(SceneError, match="decodes to zero"):
        load_scene(_scene(tmp_path, 'tangent_map = "grey.png"'))
    sc = load_scene(_scene(tmp_path, 'wetness_map = "w16.png"\nalbedo = "pal.png"'))
    assert sc.wetness_map[0, 0] == pytest.approx(40000 / 65535)


def _scene(tmp_path, mesh_lines):
    p = tmp_path / "t.toml"
    p.write_text(f"[mesh]\n{mesh_lines}\n")
    return p


def test_the_readme_example_scene_loads():
    import pathlib

    p = pathlib.Path(__file__).parents[2] / "examples" / "wet_dachshund.toml"
    sc = load_scene(p)
    assert (
        sc.fu == 0.5 and len(sc.lights) == 2 and (sc.camera.width, sc.camera.height) == (512, 384)
    )


def test_non_manifold_and_zero_uv_area_meshes(tmp_path):
    # three triangles sharing the edge 1-2: non-manifold
    (tmp_path / "fan.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n"
    )
    with pytest.raises(MeshError, match="non-manifold: 1 edge"):
        load_mesh(tmp_path / "fan.obj")
    # every UV at the same point: the texture cannot be applied
    (tmp_path / "flatuv.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.5 0.5\nf 1/1 2/1 3/1\n")
    with pytest.raises(MeshError, match="zero UV area"):
        load_mesh(tmp_path / "flatuv.obj", need_uvs=True)
