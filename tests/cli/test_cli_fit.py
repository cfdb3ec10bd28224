"""``jaxfur fit`` and ``jaxfur fit-batch`` end to end, with tmp_path and small images."""

import json

import numpy as np
import pytest

import jaxfur
from jaxfur.cli import main
from jaxfur.cli._fit import parse_target
from jaxfur.render import scene_gbuffer
from jaxfur.scene import load_scene

SCENE = "[camera]\nwidth = 48\nheight = 36\n"
SIDE = "[camera]\nwidth = 48\nheight = 36\neye = [0.3, 1.2, 4.2]\n"
RIM = (
    "[camera]\nwidth = 48\nheight = 36\n"
    "[[lights]]\ndirection = [-0.6, 0.5, -0.6]\ncolor = [1.0, 1.0, 1.0]\n"
)


@pytest.fixture(scope="module")
def setup(tiger_fit_problem):
    return (*tiger_fit_problem, jaxfur.WetDry.default())


def test_parse_target():
    t = parse_target("a/b.png:fu=0.25")
    assert (t.image, t.fu, t.fit_fu, t.scene) == ("a/b.png", 0.25, False, None)
    t = parse_target(
        "c:/x/y.png:fu=?:scene=side.toml", base="/m"
    )  # a colon in the path stays in the path
    assert (t.image, t.fu, t.fit_fu, t.scene) == ("/m/c:/x/y.png", 0.5, True, "/m/side.toml")
    assert parse_target("y.npy:scene=/abs/s.toml:fu=?0.3").scene == "/abs/s.toml"
    from jaxfur.cli._util import UsageError

    for bad, msg in [
        ("x.png", "expected IMAGE:fu=F"),
        ("x.png:fu=wet", "must be a number"),
        ("x.png:fu=1.5", "outside \\[0, 1\\]"),
        ("x.png:fu=0:fu=1", "given twice"),
    ]:
        with pytest.raises(UsageError, match=msg):
            parse_target(bad)


def test_fit_command_writes_outputs_and_failure_report(tmp_path, setup, capsys, monkeypatch):
    sc, gb, truth, targets, start = setup
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # where programs are kept
    monkeypatch.setenv("JAXFUR_KEEP_PROGRAMS", "1")  # the default (the suite turns it off)
    programs = tmp_path / "cache" / "jaxfur" / "programs"
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 48\nheight = 36\n")
    for i in range(2):
        np.save(tmp_path / f"t{i}.npy", np.asarray(targets[i]))
    truth.save(tmp_path / "truth.json")
    common = [
        "fit",
        "--scene",
        str(scene),
        "--target",
        f"{tmp_path / 't0.npy'}:fu=0",
        "--target",
        f"{tmp_path / 't1.npy'}:fu=1",
        "--params",
        "Kd,Ks,p",
        "--truth",
        str(tmp_path / "truth.json"),
    ]
    assert main(common + ["--out", str(tmp_path / "ok")]) == 0
    err = capsys.readouterr().err
    assert "fit [lm] [" in err and "/100 loss" in err  # a progress bar per step, of max_steps
    report = json.loads((tmp_path / "ok" / "report.json").read_text())
    assert report["converged"] and report["parameter_error"]["wet.Ks"]["rel_error"] < 1e-3
    # a photo fit by our LM has the thesis' prior on the ratios; those of the free fields
    # are reported, and its share of the loss (a render of the model: the images win)
    prior = report["options"]["prior"]
    assert set(prior["fields"]) == {"l", "rb", "Kd"}
    assert set(prior["ratios"]) == {"Kd"} and 0 <= prior["loss"] < 1e-3, prior
    assert (tmp_path / "ok" / "params.json").exists() and (tmp_path / "ok" / "loss.png").exists()
    kept = sorted(p.name for p in programs.iterdir())
    assert len(kept) >= 2  # prepare and the pass, kept for the next fit of this kind
    # a fit that runs out of steps still writes its report, with the reason
    assert main(common + ["--out", str(tmp_path / "bad"), "--max-steps", "1"]) == 1
    assert sorted(p.name for p in programs.iterdir()) == kept  # the same problem: loaded
    first = json.loads((tmp_path / "ok" / "report.json").read_text())["levels"][-1]
    again = json.loads((tmp_path / "bad" / "report.json").read_text())["levels"][-1]
    assert set(first["programs"].values()) == {"compiled"}
    assert first["program_seconds"].keys() == first["programs"].keys()
    assert all(t > 0 for t in first["program_seconds"].values())
    assert set(again["programs"].values()) == {"kept"} and again["programs"].keys() >= {
        "prepare",
        "pass",
    }
    report = json.loads((tmp_path / "bad" / "report.json").read_text())
    assert not report["converged"] and report["message"]
    assert (tmp_path / "bad" / "params.json").exists()  # written anyway (issue 11.3)
    # wrong size and out-of-range fu
    np.save(tmp_path / "small.npy", np.zeros((3, 4, 4), np.float32))
    assert (
        main(
            [
                "fit",
                "--scene",
                str(scene),
                "--target",
                f"{tmp_path / 'small.npy'}:fu=0",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert (
        main(
            [
                "fit",
                "--scene",
                str(scene),
                "--target",
                f"{tmp_path / 't0.npy'}:fu=2",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )


def test_compile_cache_folders(tmp_path, monkeypatch):
    """The fit's programs are kept in the user's cache folder, beside JAX's cache;
    ``--no-compile-cache`` keeps neither, ``JAXFUR_KEEP_PROGRAMS=0`` JAX's only."""
    from argparse import Namespace

    from jaxfur.cli._fit import compile_cache
    from jaxfur.cli._util import UsageError

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("JAXFUR_KEEP_PROGRAMS")  # the default: on
    assert compile_cache(Namespace(no_compile_cache=False)) == str(tmp_path / "jaxfur")
    assert compile_cache(Namespace(no_compile_cache=True)) is None
    monkeypatch.setenv("JAXFUR_KEEP_PROGRAMS", "0")  # JAX's cache only
    assert compile_cache(Namespace(no_compile_cache=False)) is None
    monkeypatch.setenv("JAXFUR_KEEP_PROGRAMS", "yes")
    with pytest.raises(UsageError, match="JAXFUR_KEEP_PROGRAMS='yes': expected 0"):
        compile_cache(Namespace(no_compile_cache=False))


@pytest.mark.extensive  # the library fits a target's wetness (test_fit.py), quick
def test_fit_command_fits_the_wetness_of_a_target(tmp_path, setup):
    """A target of unknown wetness (inside (0, 1): the bounds are the limits of a sigmoid)."""
    sc, gb, truth, targets, start = setup
    (tmp_path / "s.toml").write_text("[camera]\nwidth = 48\nheight = 36\n")
    np.save(tmp_path / "t0.npy", np.asarray(targets[0]))
    np.save(tmp_path / "t2.npy", np.asarray(jaxfur.shade(gb, truth, sc.lights, fu=0.6)))
    args = ["fit", "--scene", str(tmp_path / "s.toml"), "--params", "Kd,Ks,p"]
    args += [
        "--target",
        f"{tmp_path / 't0.npy'}:fu=0",
        "--target",
        f"{tmp_path / 't2.npy'}:fu=?0.5",
    ]
    assert main(args + ["--out", str(tmp_path / "fu")]) == 0
    report = json.loads((tmp_path / "fu" / "report.json").read_text())
    assert report["fu"][1] == pytest.approx(0.6, abs=1e-3)


def _save_views(tmp_path, truth):
    """Three targets: the front view dry, the side view wet, the front under a rim light at
    fu = 0.5."""
    out = []
    for name, text, fu in (("front", SCENE, 0.0), ("side", SIDE, 1.0), ("rim", RIM, 0.5)):
        (tmp_path / f"{name}.toml").write_text(text)
        sc = load_scene(str(tmp_path / f"{name}.toml"))
        img = np.asarray(jaxfur.shade(scene_gbuffer(sc), truth, sc.lights, fu=fu))
        np.save(tmp_path / f"{name}.npy", img)
        out.append(f"{tmp_path / name}.npy:fu={fu}:scene={tmp_path / name}.toml")
    return out


@pytest.mark.extensive  # the library's several-views fit (tests/fitting/test_fit.py) is quick
def test_fit_several_views_and_lightings(tmp_path, setup):
    sc, gb, truth, targets, start = setup
    specs = _save_views(tmp_path, truth)
    truth.save(tmp_path / "truth.json")
    args = [
        "fit",
        "--params",
        "Kd,Ks,p",
        "--truth",
        str(tmp_path / "truth.json"),
        "--out",
        str(tmp_path / "views"),
    ]
    assert main(args + sum((["--target", s] for s in specs), [])) == 0
    report = json.loads((tmp_path / "views" / "report.json").read_text())
    assert [t["scene"].rsplit("/", 1)[-1] for t in report["targets"]] == [
        "front.toml",
        "side.toml",
        "rim.toml",
    ]
    for k, e in report["parameter_error"].items():
        assert e["rel_error"] < 1e-3, k
    # views of different sizes cannot share one residual
    (tmp_path / "big.toml").write_text("[camera]\nwidth = 64\nheight = 36\n")
    np.save(tmp_path / "big.npy", np.zeros((3, 36, 64), np.float32))
    bad = specs[:1] + [f"{tmp_path / 'big.npy'}:fu=0:scene={tmp_path / 'big.toml'}"]
    assert main(args + sum((["--target", s] for s in bad), [])) == 2


def _manifest(tmp_path, truths, extra=""):
    (tmp_path / "s.toml").write_text(SCENE)
    sc = load_scene(str(tmp_path / "s.toml"))
    gb = scene_gbuffer(sc)
    text = extra
    for name, t in truths.items():
        for fu in (0.0, 1.0):
            np.save(
                tmp_path / f"{name}{int(fu)}.npy", np.asarray(jaxfur.shade(gb, t, sc.lights, fu=fu))
            )
        t.save(tmp_path / f"{name}_truth.json")
        text += (
            f'[[fit]]\nname = "{name}"\nscene = "s.toml"\n'
            f'targets = ["{name}0.npy:fu=0", "{name}1.npy:fu=1"]\n'
            f'truth = "{name}_truth.json"\n'
        )
    (tmp_path / "batch.toml").write_text(text)
    return tmp_path / "batch.toml"


def test_fit_batch_command(tmp_path, capsys):
    truths = {"tiger": jaxfur.preset("tiger"), "dog": jaxfur.preset("dog")}
    manifest = _manifest(tmp_path, truths)
    assert main(["fit-batch", str(manifest), "--params", "Ks", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert set(summary["fits"]) == {"tiger", "dog"} and all(
        f["converged"] for f in summary["fits"].values()
    )
    for name, t in truths.items():
        rep = json.loads((tmp_path / "out" / name / "report.json").read_text())
        assert (
            rep["parameter_error"]["wet.Ks"]["rel_error"] < 1e-3 and "wet.Ks" in rep["std_errors"]
        )
        fitted = jaxfur.WetDry.load(tmp_path / "out" / name / "params.json")
        assert float(fitted.wet.Ks) == pytest.approx(float(t.wet.Ks), rel=1e-3)
    out = capsys.readouterr()
    assert "2/2 fits converged" in out.out
    assert (
        "fit-batch [lm] [" in out.err and "2/2 done" in out.err
    )  # a progress bar per batched step


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "expected \\[\\[fit\\]\\] tables"),
        ('[[fit]]\nname = "a"\ntargets = ["x.npy:fu=0"]\ncolour = 1\n', "unknown key"),
        ('[[fit]]\nname = "a/b"\ntargets = ["x.npy:fu=0"]\n', "unique folder name"),
        ('[[fit]]\nname = "a"\ntargets = ["x.npy:fu=?"]\n', "every fu given"),
        ('[[fit]]\nname = "a"\ntargets = "x.npy:fu=0"\n', "must be a list"),
        (
            '[[fit]]\nname = "a"\ntargets = ["x.npy:fu=0"]\n'
            '[[fit]]\nname = "b"\ntargets = ["x.npy:fu=0", "y.npy:fu=1"]\n',
            "same number of targets",
        ),
        ("[[fit\n", "manifest"),
    ],
)
def test_fit_batch_bad_manifest(tmp_path, capsys, text, message):
    import re

    (tmp_path / "m.toml").write_text(text)
    assert main(["fit-batch", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert not (tmp_path / "o").exists()


def test_targets_in_16_bit_and_palette_png_decode_like_8_bit(tmp_path):
    """A user's photo may be 16-bit grey or a palette PNG: both are read, sRGB-decoded, and
    agree with the 8-bit RGB file of the same picture."""
    from PIL import Image

    from jaxfur.cli._fit import load_target

    rng = np.random.default_rng(1)
    grey = rng.integers(0, 256, (6, 8), dtype=np.uint8)
    Image.fromarray(np.repeat(grey[..., None], 3, -1)).save(tmp_path / "rgb.png")
    Image.fromarray(grey.astype(np.uint16) * 257).save(
        tmp_path / "grey16.png"
    )  # 16-bit, same values
    Image.fromarray(np.repeat(grey[..., None], 3, -1)).convert(
        "P", palette=Image.Palette.ADAPTIVE, colors=256
    ).save(tmp_path / "pal.png")
    ref = load_target(str(tmp_path / "rgb.png"), (6, 8), "--target")
    assert ref.shape == (3, 6, 8)
    np.testing.assert_allclose(
        load_target(str(tmp_path / "grey16.png"), (6, 8), "--target"), ref, atol=1e-6
    )
    pal = load_target(str(tmp_path / "pal.png"), (6, 8), "--target")
    assert np.abs(pal - ref).max() < 0.02  # an adaptive palette may merge near greys


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--solver", "newton"], "--solver 'newton': choose from lm, lm-qr"),
        (["--max-steps", "0"], "--max-steps 0: expected 1 to 10000"),
        (["--params", "Kd,ni"], "--params: 'ni' cannot be fitted"),
        (["--params", "colour"], "--params: 'colour' cannot be fitted"),
        # found by the library when it knows the scene (free=), said with the CLI's flag
        (["--params", "Kd,light[4]"], "--params: 'light[4]': the scene has 2 light(s)"),
    ],
)
def test_fit_bad_options_exit_2(tmp_path, capsys, extra, message):
    (tmp_path / "s.toml").write_text(SCENE)
    np.save(tmp_path / "t.npy", np.zeros((3, 36, 48), np.float32))
    args = [
        "fit",
        "--scene",
        str(tmp_path / "s.toml"),
        "--target",
        f"{tmp_path / 't.npy'}:fu=0",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(args + extra) == 2
    err = capsys.readouterr().err
    assert message in err and "free:" not in err


def test_fit_bad_targets_exit_2(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(SCENE)
    bad = np.zeros((3, 36, 48), np.float32)
    bad[1, 2, 3] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    base = ["fit", "--scene", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]
    for spec, message in [
        (f"{tmp_path / 'nan.npy'}:fu=0", "1 NaN/Inf values"),
        (f"{tmp_path / 'missing.png'}:fu=0", "not found"),
    ]:
        assert main(base + ["--target", spec]) == 2
        assert message in capsys.readouterr().err


def test_fit_out_must_be_a_folder(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(SCENE)
    np.save(tmp_path / "t.npy", np.zeros((3, 36, 48), np.float32))
    (tmp_path / "file").write_text("x")
    args = [
        "fit",
        "--scene",
        str(tmp_path / "s.toml"),
        "--target",
        f"{tmp_path / 't.npy'}:fu=0",
        "--out",
        str(tmp_path / "file"),
    ]
    assert main(args) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


def test_fit_mask_leaves_out_what_the_model_does_not_show(tmp_path, setup):
    """A photo with something in front of the animal (here: the right half painted
    grey): without a mask the least-squares fit is pulled off, with one it recovers the
    truth (least squares, one solve: the mask is what is tested, not the robust loss or
    the texture's second solve of the photo default)."""
    from PIL import Image

    sc, gb, truth, targets, start = setup
    (tmp_path / "s.toml").write_text(SCENE)
    bad = np.asarray(targets).copy()
    bad[:, :, :, 24:] = 0.3
    for i in range(2):
        np.save(tmp_path / f"t{i}.npy", bad[i])
    white = np.zeros((36, 48), np.uint8)
    white[:, :24] = 255
    Image.fromarray(white).save(tmp_path / "m.png")
    truth.save(tmp_path / "truth.json")
    common = [
        "fit",
        "--scene",
        str(tmp_path / "s.toml"),
        "--params",
        "Kd,Ks,p",
        "--loss",
        "l2",
        "--texture-sigma",
        "0",
        "--truth",
        str(tmp_path / "truth.json"),
        "--target",
        f"{tmp_path / 't0.npy'}:fu=0",
        "--target",
        f"{tmp_path / 't1.npy'}:fu=1",
    ]
    main(common + ["--out", str(tmp_path / "plain")])
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())
    assert max(e["rel_error"] for e in plain["parameter_error"].values()) > 0.05
    assert (
        main(common + ["--mask", str(tmp_path / "m.png"), "--out", str(tmp_path / "masked")]) == 0
    )
    masked = json.loads((tmp_path / "masked" / "report.json").read_text())
    assert max(e["rel_error"] for e in masked["parameter_error"].values()) < 1e-3
    assert masked["targets"][0]["mask"].endswith("m.png")
    # a mask of the wrong size, or black everywhere
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tmp_path / "small.png")
    Image.fromarray(np.zeros((36, 48), np.uint8)).save(tmp_path / "black.png")
    assert main(common + ["--mask", str(tmp_path / "small.png"), "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()  # refused before any output folder is made
    assert (
        main(
            common[:-2]
            + [
                "--target",
                f"{tmp_path / 't1.npy'}:fu=1:mask={tmp_path / 'black.png'}",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )


@pytest.mark.extensive
def test_fit_in_float32_as_users_run_it(tmp_path, setup):
    """The test session runs with x64 on (for the references); users do not. A fresh
    process fits in float32 end to end, by the command line, from 8-bit PNG targets."""
    import os
    import subprocess
    import sys

    from jaxfur.scene import save_png

    sc, gb, truth, targets, start = setup
    (tmp_path / "s.toml").write_text(SCENE)
    for i in range(2):
        save_png(tmp_path / f"t{i}.png", np.asarray(targets[i]))
    truth.save(tmp_path / "truth.json")
    code = (
        "import sys, jax; from jaxfur.cli import main; assert not jax.config.jax_enable_x64; "
        "sys.exit(main(sys.argv[1:]))"
    )
    args = [
        "fit",
        "--scene",
        str(tmp_path / "s.toml"),
        "--params",
        "Kd,Ks,p",
        "--truth",
        str(tmp_path / "truth.json"),
        "--target",
        f"{tmp_path / 't0.png'}:fu=0",
        "--target",
        f"{tmp_path / 't1.png'}:fu=1",
        "--out",
        str(tmp_path / "o"),
    ]
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}
    r = subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["converged"]
    for k, e in report["parameter_error"].items():  # 8-bit targets: quantisation bounds the error
        assert e["rel_error"] < 5e-3 and e["abs_error"] <= 4 * report["std_errors"][k] + 1e-6, k
