import json

import numpy as np
import pytest
from PIL import Image

from jaxfur.cli import main


def test_render_default_is_the_dog(tmp_path, capsys):
    out = tmp_path / "fur.png"
    # 48x36: the size of the fitting tests' dog, whose shading program this one is
    assert main(["render", "--out", str(out), "--width", "48", "--height", "36"]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (36, 48, 3) and img.dtype == np.uint8
    assert img.sum() > 0 and img[0, 0].sum() == 0  # an animal on black
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("backend", ["jax", "gl"])
def test_render_strip_linear_ssaa(tmp_path, backend):
    out, lin = tmp_path / "strip.png", tmp_path / "strip.npy"
    args = [
        "render",
        "--out",
        str(out),
        "--linear",
        str(lin),
        "--width",
        "32",
        "--height",
        "24",
        "--strip",
        "3",
        "--backend",
        backend,
        "--ssaa",
        "2",
        "--preset",
        "tiger",
    ]
    assert main(args) == 0
    a = np.load(lin)
    assert a.shape == (3, 24, 96) and a.dtype == np.float32 and np.isfinite(a).all()
    enc = np.where(a <= 0.0031308, 12.92 * a, 1.055 * np.clip(a, 0.0031308, 1) ** (1 / 2.4) - 0.055)
    assert (
        np.abs(
            np.round(np.clip(enc, 0, 1) * 255).transpose(1, 2, 0) - np.asarray(Image.open(out))
        ).max()
        <= 1
    )


def test_render_analytic(tmp_path):
    out = tmp_path / "a.png"
    args = [
        "render",
        "--analytic",
        "sphere",
        "--width",
        "16",
        "--out",
        str(out),
        "--wetness-map",
        "height",
        "--tangent-map",
        "--fu",
        "0.5",
    ]
    assert main(args) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (16, 16, 3) and img[8, 8].sum() > 0 and img[0, 0].sum() == 0


def test_render_params_json(tmp_path):
    import jaxfur

    path = tmp_path / "p.json"
    jaxfur.preset("dalmatian").save(path)
    assert (
        main(
            [
                "render",
                "--out",
                str(tmp_path / "a.png"),
                "--width",
                "16",
                "--height",
                "12",
                "--params",
                str(path),
                "--fu",
                "1",
            ]
        )
        == 0
    )


def test_parity_json(tmp_path, capsys):
    """The built-in dog (the scene file sets only the camera's size: 48x36, the size of the
    other tests' dog, not the default 512x384)."""
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 48\nheight = 36\n")
    assert main(["parity", "--scene", str(scene), "--json", "--fu", "0.5"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"max_abs_error", "mean_abs_error", "frac_over_1e-4"}
    assert res["max_abs_error"] <= 1e-4


def test_animate(tmp_path):
    out = tmp_path / "w.gif"
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 32\nheight = 24\n")
    assert (
        main(["animate", "--scene", str(scene), "--frames", "3", "--out", str(out), "--drying"])
        == 0
    )
    gif = Image.open(out)
    assert gif.n_frames == 3
    sheet = np.asarray(Image.open(tmp_path / "w_sheet.png"))
    assert sheet.shape == (48, 96, 3)
    assert sheet[24:, :32].max() == 0  # the first difference image is empty


@pytest.mark.parametrize(
    "args,message",
    [
        (["--fu", "1.5"], "outside [0, 1]"),
        (["--preset", "wolf"], "unknown preset"),
        (["--width", "0"], "1 to 8192"),
        (["--strip", "1"], "--strip"),
        (["--out", "/nonexistent/dir/x.png"], "does not exist"),
        (["--params", "/nonexistent.json"], "--params /nonexistent.json: file not found"),
        (["--scene", "/nonexistent.toml"], "scene file /nonexistent.toml: file not found"),
        (["--float64", "--backend", "gl"], "--float64"),
    ],
)
def test_bad_input_exit_2(tmp_path, capsys, args, message):
    argv = ["render", "--width", "8", "--height", "8"] + (
        args if "--out" in args else args + ["--out", str(tmp_path / "x.png")]
    )
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


def test_list_presets(capsys):
    assert main(["render", "--list-presets"]) == 0
    assert "dalmatian" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", ["render", "parity", "animate"])
def test_help_exits_cleanly(cmd):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0


def test_version_prints_the_installed_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"jaxfur {version('jaxfur')}\n"


def test_the_extension_decides_the_format(tmp_path):
    for name, fmt in (("o.jpg", "JPEG"), ("o.tif", "TIFF"), ("o.png", "PNG")):
        out = tmp_path / name
        assert main(["render", "--width", "16", "--height", "12", "--out", str(out)]) == 0
        with Image.open(out) as im:
            assert im.format == fmt and im.size == (16, 12)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.jpg", "o.png", "o.tif"]


def test_animate_sheet_wraps_into_rows(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 1500\nheight = 4\n")
    out = tmp_path / "w.gif"
    assert main(["animate", "--scene", str(scene), "--frames", "5", "--out", str(out)]) == 0
    sheet = np.asarray(Image.open(tmp_path / "w_sheet.png"))
    # 4096 // 1500 = 2 columns, 3 rows of (frame, difference): 8 px each
    assert sheet.shape == (3 * 2 * 4, 2 * 1500, 3)
    assert sheet[4:8, :1500].max() == 0  # the first difference image is empty
    assert sheet[16:20, 1500:].max() == 0  # the unused sixth cell stays black
    with Image.open(out) as gif:
        assert gif.n_frames == 5 and gif.size == (1500, 4)


@pytest.mark.parametrize("flag", [[], ["--no-asset-cache"]])
def test_a_mesh_file_is_kept_in_the_user_cache_unless_asked_not_to(tmp_path, monkeypatch, flag):
    from jaxfur.scene import _mesh

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(_mesh, "_PARSED", {})  # as a fresh process
    (tmp_path / "tet.obj").write_text(
        "v 0 0 0.5\nv 0.5 0 -0.3\nv -0.5 0 -0.3\nv 0 0.6 0\nf 1 2 4\nf 2 3 4\nf 3 1 4\nf 1 3 2\n"
    )
    (tmp_path / "s.toml").write_text(
        '[mesh]\npath = "tet.obj"\n[camera]\neye = [0, 0.3, 2]\nwidth = 16\nheight = 12\n'
    )
    out = tmp_path / "t.png"
    args = ["render", "--scene", str(tmp_path / "s.toml"), "--backend", "gl", "--out", str(out)]
    assert main(args + flag) == 0 and out.exists()
    folder = tmp_path / "xdg" / "jaxfur" / "mesh"
    kept = list(folder.glob("*.npz")) if folder.exists() else []
    assert len(kept) == (0 if flag else 1)


def test_the_render_commands_use_the_session_compile_cache(tmp_path):
    """``jax_compile_cache`` leaves a cache folder JAX already has (the test session's)
    alone; ``--no-compile-cache`` is a flag of every scene command, and says no."""
    from argparse import Namespace

    import jax

    from jaxfur.cli._util import jax_compile_cache

    before = jax.config.jax_compilation_cache_dir
    assert before  # tests/conftest.py's
    assert jax_compile_cache(Namespace(no_compile_cache=False))
    assert jax.config.jax_compilation_cache_dir == before
    assert not jax_compile_cache(Namespace(no_compile_cache=True))
    out = tmp_path / "o.png"
    assert main(["render", "--width", "16", "--height", "12", "--no-compile-cache",
                 "--out", str(out)]) == 0  # fmt: skip
    assert out.exists()


@pytest.mark.extensive  # two fresh processes
def test_a_second_render_compiles_nothing(tmp_path):
    """In fresh processes (the executable's way), ``jaxfur render`` fills JAX's cache in
    the user's cache folder; the same render again adds no entry (it loaded them);
    ``--no-compile-cache`` makes no cache folder."""
    import os
    import subprocess
    import sys

    def render(cache, *extra):
        env = dict(os.environ, XDG_CACHE_HOME=str(cache))
        for k in ("JAX_COMPILATION_CACHE_DIR", "XLA_FLAGS"):
            env.pop(k, None)
        argv = ["render", "--width", "32", "--height", "24", "--out", str(tmp_path / "o.png")]
        subprocess.run([sys.executable, "-m", "jaxfur", *argv, *extra], env=env, check=True,
                       capture_output=True)  # fmt: skip

    xla = tmp_path / "c" / "jaxfur" / "xla"
    render(tmp_path / "c")
    first = sorted(p.name for p in xla.iterdir())
    assert first
    render(tmp_path / "c")
    assert sorted(p.name for p in xla.iterdir()) == first
    render(tmp_path / "n", "--no-compile-cache")
    assert not (tmp_path / "n" / "jaxfur" / "xla").exists()


def test_the_compile_cache_folder_is_the_users_or_none(tmp_path):
    """In a fresh process: the cache goes to ``$XDG_CACHE_HOME/jaxfur/xla``; where that
    cannot be made (the cache home is a file) the command runs without one, JAX left
    unconfigured (no warning at every compile)."""
    import os
    import subprocess
    import sys

    code = (
        "import jax; from argparse import Namespace; "
        "from jaxfur.cli._util import jax_compile_cache; "
        "print(jax_compile_cache(Namespace(no_compile_cache=False)), "
        "jax.config.jax_compilation_cache_dir)"
    )

    def run(home):
        env = dict(os.environ, XDG_CACHE_HOME=str(home))
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True)  # fmt: skip
        return out.stdout.split()

    assert run(tmp_path / "home") == ["True", str(tmp_path / "home" / "jaxfur" / "xla")]
    (tmp_path / "file").write_text("")
    assert run(tmp_path / "file") == ["False", "None"]
