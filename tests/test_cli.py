import numpy as np
import pytest
from PIL import Image

from jaxfur.cli import main


def test_render_default_writes_png(tmp_path, capsys):
    out = tmp_path / "fur.png"
    assert main(["render", "--out", str(out), "--width", "32"]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (32, 32, 3) and img.dtype == np.uint8
    assert img[16, 16].sum() > 0 and img[0, 0].sum() == 0  # sphere in the middle, black corner
    assert "wrote" in capsys.readouterr().out


def test_render_strip_and_linear(tmp_path):
    out, lin = tmp_path / "strip.png", tmp_path / "strip.npy"
    args = ["render", "--out", str(out), "--linear", str(lin), "--width", "16", "--strip", "3",
            "--wetness-map", "height", "--preset", "tiger", "--tangent-map"]  # fmt: skip
    assert main(args) == 0
    assert np.asarray(Image.open(out)).shape == (16, 48, 3)
    a = np.load(lin)
    assert a.shape == (3, 16, 48) and a.dtype == np.float32 and np.isfinite(a).all()
    # sRGB PNG is the encoded linear image
    enc = np.where(a <= 0.0031308, 12.92 * a, 1.055 * np.clip(a, 0.0031308, 1) ** (1 / 2.4) - 0.055)
    assert np.abs(np.round(np.clip(enc, 0, 1) * 255).transpose(1, 2, 0) - np.asarray(Image.open(out))).max() <= 1


def test_render_params_json(tmp_path):
    import jaxfur

    path = tmp_path / "p.json"
    jaxfur.preset("dalmatian").save(path)
    assert main(["render", "--out", str(tmp_path / "a.png"), "--width", "8", "--params", str(path), "--fu", "1"]) == 0


@pytest.mark.parametrize(
    "args,message",
    [
        (["--fu", "1.5"], "outside [0, 1]"),
        (["--preset", "wolf"], "unknown preset"),
        (["--width", "0"], "positive"),
        (["--strip", "1"], "--strip"),
        (["--out", "/nonexistent/dir/x.png"], "does not exist"),
        (["--params", "/nonexistent.json"], "cannot read"),
    ],
)
def test_bad_input_exit_2(tmp_path, capsys, args, message):
    argv = ["render", "--width", "8"] + (args if "--out" in args else args + ["--out", str(tmp_path / "x.png")])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


def test_list_presets(capsys):
    assert main(["render", "--list-presets"]) == 0
    assert "dalmatian" in capsys.readouterr().out


def test_help_exits_cleanly(capsys):
    with pytest.raises(SystemExit) as e:
        main(["render", "--help"])
    assert e.value.code == 0
