"""Parity of the GLSL renderer with JAX on the built-in dog with the new maps: every
preset wearing its own breed texture, the hair-flow tangent map, the rain wetness map and
the sun drying map (per-vertex maps through the G-buffer pass), and a mesh file without
UVs with per-vertex rain and sun maps (issue 9)."""

import numpy as np
import pytest

import jaxfur
from jaxfur.render import parity
from jaxfur.scene import load_scene

BOUND = 1e-4  # the contract: max abs error over the covered samples
# A regression bound beside it: measured <= 1.5e-7 on every case here (llvmpipe).
REGRESSION = 2e-6
SIZE = "[camera]\nwidth = 48\nheight = 36\n"


def check(res: dict) -> None:
    assert res["max_abs_error"] <= BOUND and res["frac_over_1e-4"] == 0.0, res
    assert res["max_abs_error"] <= REGRESSION, res


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenes")
    (d / "rain.toml").write_text(SIZE)  # the built-in defaults: flow, rain
    (d / "sun.toml").write_text('[mesh]\ndrying_map = "sun"\nsun = [0.3, 1.0, -0.4]\n' + SIZE)
    return d


# the textured dalmatian and the default preset in the default suite; the other presets'
# parameters have their parity on the analytic sphere (tests/gl/test_glsl_parity.py), and
# here with --extensive (each about 0.6 s of rendering: the suite's time)
_DEFAULT_TIER = ("dalmatian", "brown_dachshund")


@pytest.mark.parametrize(
    "name",
    [
        n if n in _DEFAULT_TIER else pytest.param(n, marks=pytest.mark.extensive)
        for n in jaxfur.PRESETS
    ],
)
def test_parity_every_preset_with_its_texture_and_the_new_maps(scene_files, name):
    rain = load_scene(scene_files / "rain.toml", preset=name)
    sun = load_scene(scene_files / "sun.toml", preset=name)
    assert rain.wetness_map.ndim == 1 and sun.drying_map.ndim == 1  # per vertex
    assert rain.tangent_map is not None
    check(parity(rain, fu=0.0))
    check(parity(rain, fu=0.6))  # partly wet: the rain map's onsets
    check(parity(sun, fu=0.4, drying=True))


def test_parity_mesh_file_without_uvs_with_per_vertex_maps(tmp_path):
    th, ph = np.meshgrid(np.linspace(0.15, np.pi - 0.15, 10), np.linspace(0, 2 * np.pi, 20))
    v = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1)
    v = v.reshape(-1, 3)
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    n_lon, n_lat = 20, 10
    for i in range(n_lon - 1):
        for j in range(n_lat - 1):
            a, b = i * n_lat + j + 1, (i + 1) * n_lat + j + 1
            lines += [f"f {a} {a + 1} {b + 1}", f"f {a} {b + 1} {b}"]
    (tmp_path / "band.obj").write_text("\n".join(lines) + "\n")  # an open band: two-sided
    (tmp_path / "s.toml").write_text(
        '[mesh]\npath = "band.obj"\nwetness_map = "rain"\ndrying_map = "sun"\n'
        + SIZE
        + '[fur]\npreset = "tiger"\n'
    )
    sc = load_scene(tmp_path / "s.toml")
    assert sc.mesh.uvs is not None and sc.wetness_map.shape == (len(v),)
    check(parity(sc, fu=0.5))
    check(parity(sc, fu=0.5, drying=True))
