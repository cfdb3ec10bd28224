"""``--preset`` swaps the breed texture with the parameters on the built-in dog, and a
camera that sees nothing is an error that says so (issue 9, item 4)."""

import numpy as np

from jaxfur.cli import main

LUMA = np.array([0.2126, 0.7152, 0.0722])


def _render(tmp_path, name, *extra):
    lin = tmp_path / f"{name}.npy"
    args = ["render", "--out", str(tmp_path / f"{name}.png"), "--linear", str(lin)]
    assert main(args + ["--width", "48", "--height", "36", "--fu", "0", *extra]) == 0
    img = np.load(lin)
    fur = img.sum(0) > 0
    assert fur.mean() > 0.1
    return np.median((img.transpose(1, 2, 0) @ LUMA)[fur])


def test_preset_black_dachshund_renders_a_black_dog(tmp_path):
    brown = _render(tmp_path, "brown")
    black = _render(tmp_path, "black", "--preset", "black_dachshund")
    white = _render(tmp_path, "dalmatian", "--preset", "dalmatian")
    # the texture follows the preset: the black and tan's median is a black pixel, far
    # darker than the red-brown dog (albedo 0.022 vs ~0.15 luminance), the dalmatian lighter
    assert black < 0.3 * brown < 0.3 * white


def test_no_covered_pixel_is_an_error(tmp_path, capsys):
    scene = tmp_path / "away.toml"
    scene.write_text(
        "[camera]\neye = [0.0, 0.5, 5.0]\ntarget = [0.0, 0.5, 10.0]\nwidth = 16\nheight = 12\n"
    )
    out = tmp_path / "x.png"
    for cmd in (["render", "--out", str(out)], ["animate", "--out", str(tmp_path / "x.gif")]):
        code = main(cmd + ["--scene", str(scene)])
        err = capsys.readouterr().err
        assert code == 2 and "sees no part of the mesh" in err and "away.toml" in err
    assert not out.exists() and not (tmp_path / "x.gif").exists()

    assert main(["parity", "--scene", str(scene)]) == 2
    assert "sees no part of the mesh" in capsys.readouterr().err
