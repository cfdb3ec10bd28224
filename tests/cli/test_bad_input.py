"""Every bad input gets a clean exit (issue 12), over every command it applies to.

Each case runs ``main([...])`` and checks what the README promises: exit code 2, one line
on stderr naming the file/option and the key or value, no traceback, and the folder
byte-identical afterwards (inputs untouched, nothing half-written, no stray temporary, no
folder created). Every case is refused before any shading is compiled, so the module is
fast; the cases that need work (a failed fit, Ctrl-C) are at the end.

Case classes: unreadable inputs; typed TOML keys; non-finite and absurd values; parameter
files; output paths; outputs that are inputs; images over their pixel limit; budgets (GL
size, memory); late checks of fit/fit-batch; one-line argument errors; Ctrl-C.
"""

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import jaxfur
from jaxfur.cli import main

W, H = 32, 24
SCENE = f"[camera]\nwidth = {W}\nheight = {H}\n"
ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False
SCENE_COMMANDS = ("render", "parity", "animate", "preview", "fit", "fit-batch")
ALL_COMMANDS = SCENE_COMMANDS + ("calibrate",)


def png_declaring(path, width, height):
    """A valid PNG header declaring ``width x height`` with one tiny compressed row: a few
    hundred bytes that a naive reader would expand to ``3 width height`` bytes."""

    def chunk(kind, data):
        c = kind + data
        return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" * (3 * min(width, 1024) + 1))
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
    )
    return path


@pytest.fixture
def files(tmp_path):
    """A small valid setup: scene, params, targets, photos, manifest; paths by role."""
    (tmp_path / "s.toml").write_text(SCENE)
    jaxfur.preset("tiger").save(tmp_path / "p.json")
    np.save(tmp_path / "t.npy", np.zeros((3, H, W), np.float32))
    Image.fromarray(np.full((H, W, 3), 120, np.uint8)).save(tmp_path / "photo.png")
    Image.fromarray(np.full((H, W, 3), 90, np.uint8)).save(tmp_path / "wet.png")
    (tmp_path / "m.toml").write_text(
        '[[fit]]\nname = "a"\nscene = "s.toml"\ntargets = ["t.npy:fu=0"]\n'
    )
    return tmp_path


def argv(cmd, d, *, scene=None, params=None, out=None, extra=()):
    """The command line of ``cmd`` in folder ``d``, with ``scene``/``params``/``out`` replaced.

    ``params`` goes to ``--params`` (render, parity, animate, preview) or ``--start`` (fit,
    fit-batch); fit-batch's scene goes into a manifest ``m2.toml`` written here.
    """
    scene = str(d / "s.toml") if scene is None else scene
    if cmd in ("render", "parity", "animate", "preview"):
        a = [cmd, "--scene", scene]
        if cmd == "render":
            a += ["--out", str(d / "o.png") if out is None else out]
        if cmd == "animate":
            a += ["--frames", "2", "--out", str(d / "o.gif") if out is None else out]
        if cmd == "preview":
            a += ["--offscreen", "--frames", "1"]
        if params is not None:
            a += ["--params", params]
    elif cmd == "fit":
        a = ["fit", "--scene", scene, "--target", f"{d / 't.npy'}:fu=0", "--params", "Kd"]
        a += ["--max-steps", "1", "--out", str(d / "fo") if out is None else out]
        if params is not None:
            a += ["--start", params]
    elif cmd == "fit-batch":
        manifest = d / "m.toml"
        if scene != str(d / "s.toml"):
            manifest = d / "m2.toml"
            manifest.write_text(
                f'[[fit]]\nname = "a"\nscene = {json.dumps(scene)}\ntargets = ["t.npy:fu=0"]\n'
            )
        a = ["fit-batch", str(manifest), "--params", "Kd", "--max-steps", "1"]
        a += ["--out", str(d / "bo") if out is None else out]
        if params is not None:
            a += ["--start", params]
    else:  # calibrate
        a = ["calibrate", "--dry", str(d / "photo.png"), "--wet", str(d / "wet.png")]
        a += ["--box", "0,0,8,8", "--out", str(d / "c.json") if out is None else out]
    return a + list(extra)


def spread(cases, commands=SCENE_COMMANDS):
    """``(command, case)`` pairs: every case on the first command and each on one other
    command in turn, so every command meets every case class at 2x (not 6x) the cases."""
    out = []
    for i, case in enumerate(cases):
        out += [(commands[0], case), (commands[1 + i % (len(commands) - 1)], case)]
    return out


def put(path, data):
    """Write ``data`` (bytes or text) to ``path``; return the path."""
    path.write_bytes(data) if isinstance(data, bytes) else path.write_text(data)
    return path


def snapshot(d):
    out = {}
    for root, dirs, names in os.walk(d):
        for n in dirs:
            out[os.path.relpath(os.path.join(root, n), d)] = "dir"
        for n in names:
            p = os.path.join(root, n)
            out[os.path.relpath(p, d)] = "link" if os.path.islink(p) else open(p, "rb").read()
    return out


def refused(capsys, d, args, *needles):
    """Run; assert exit 2, one stderr line holding every needle, no traceback, and the
    folder unchanged. Returns the line."""
    before = snapshot(d)
    rc = main(args)
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    assert snapshot(d) == before, "files changed or left behind"
    return lines[0]


# -- 1. unreadable inputs: a folder, a symlink loop, a missing file, invalid UTF-8 -----------


UNREADABLE = {
    "folder": (lambda d: (d / "sub").mkdir() or d / "sub", "is a folder, not a file"),
    "symlink-loop": (
        lambda d: os.symlink(d / "loop", d / "loop") or d / "loop",
        "symbolic link loop",
    ),
    "missing": (lambda d: d / "missing.toml", "file not found"),
    "utf8": (
        lambda d: put(d / "u.toml", b"[camera]\nwidth = 3\n# \xff\xfe\n"),
        "not UTF-8 text (byte 0xff",
    ),
    "syntax": (lambda d: put(d / "x.toml", "[camera\n"), "not valid TOML"),
}


@pytest.mark.parametrize("cmd,case", spread(list(UNREADABLE)))
def test_unreadable_scene(files, capsys, cmd, case):
    make, needle = UNREADABLE[case]
    path = str(make(files))
    refused(capsys, files, argv(cmd, files, scene=path), needle, os.path.basename(path))


@pytest.mark.skipif(ROOT, reason="root reads files whatever their mode")
@pytest.mark.parametrize("cmd", SCENE_COMMANDS)
def test_unreadable_scene_permission(files, capsys, cmd):
    (files / "s.toml").chmod(0)
    try:
        refused(capsys, files, argv(cmd, files), "permission denied", "s.toml")
    finally:
        (files / "s.toml").chmod(0o644)


@pytest.mark.parametrize(
    "flag,make,needle",
    [
        ("--dry", lambda d: (d / "sub").mkdir() or d / "sub", "is a folder"),
        ("--wet", lambda d: d / "nope.png", "file not found"),
        (
            "--dry",
            lambda d: put(d / "r.png", os.urandom(200)),
            "cannot read image",
        ),
    ],
)
def test_unreadable_photo(files, capsys, flag, make, needle):
    a = argv("calibrate", files)
    a[a.index(flag) + 1] = str(make(files))
    refused(capsys, files, a, flag, needle)


def test_random_bytes_mesh(files, capsys):
    (files / "r.obj").write_bytes(bytes(range(256)) * 4)
    (files / "m.toml").write_text(SCENE + '[mesh]\npath = "r.obj"\n')
    refused(capsys, files, argv("render", files, scene=str(files / "m.toml")), "r.obj", "UTF-8")


# -- 2. typed TOML keys and 3. non-finite or absurd values ------------------------------------

SCENE_VALUES = [
    ("[camera]\nwidth = 64.5\n", "[camera] width = 64.5: expected an integer from 1 to 8192"),
    ("[camera]\nwidth = true\n", "[camera] width = true: expected an integer"),
    ('[camera]\nwidth = "64"\n', '[camera] width = "64": expected an integer'),
    ('[camera]\neye = [1, "a", 2]\n', '[camera] eye = [1, "a", 2]: expected a list of 3'),
    ("[camera]\nfov_y = inf\n", "[camera] fov_y = inf: expected a number in (0, 180)"),
    ("[fur]\nfu = [0.5]\n", "[fur] fu = [0.5]: expected a number in [0, 1]"),
    ("[fur]\nlift = [1]\n", "[fur] lift = [1]: expected a number in [0, 10]"),
    ("[fur]\nlift = nan\n", "[fur] lift = nan"),
    ("[fur]\nlift = inf\n", "[fur] lift = inf"),
    ("[fur]\nlift = -0.5\n", "[fur] lift = -0.5"),
    ("[mesh]\nalbedo = 5\n", "[mesh] albedo = 5: expected"),
    ("[mesh]\npath = 5\n", "[mesh] path = 5: expected a mesh file name"),
    ("[[lights]]\ndirection = [0, 1, 0]\ncolor = [1e30, 1, 1]\n", "lights[0].color = [1e+30"),
    ("[[lights]]\ndirection = [0, 1, 0]\ncolor = [nan, 1, 1]\n", "lights[0].color = [nan"),
    ("[[lights]]\ndirection = [0, 1, 0]\ncolor = [-1, 1, 1]\n", "lights[0].color = [-1"),
    ("[[lights]]\ndirection = [nan, 1, 0]\n", "lights[0].direction = [nan"),
    ("lights = 5\n", "lights = 5: expected [[lights]] tables"),
    ("mesh = 5\n", "[mesh] = 5: expected a table"),
    ("[camera]\nwidht = 64\n", "[camera]: unknown key(s) widht"),
    ('[fur]\nparams = "p.json"\npreset = "tiger"\n', "both preset and params"),
]


@pytest.mark.parametrize(
    "cmd,case", spread(SCENE_VALUES), ids=lambda v: v[0] if isinstance(v, tuple) else v
)
def test_scene_values(files, capsys, cmd, case):
    text, needle = case
    (files / "bad.toml").write_text(text)
    refused(capsys, files, argv(cmd, files, scene=str(files / "bad.toml")), "bad.toml", needle)


# -- 3b. parameter files: missing fields, absurd values, types -------------------------------


def _params_text(change):
    d = jaxfur.preset("tiger").to_dict()
    change(d)
    return json.dumps(d)


PARAMS = [
    (lambda d: d["dry"].pop("Kdskin"), "dry: missing field(s) Kdskin"),
    (lambda d: d["dry"].update(Kd=3e38), "dry.Kd = 3e+38: above the limit 1000"),
    (lambda d: d["wet"].update(Ks=float("nan")), "wet.Ks = nan: expected finite"),
    (lambda d: d["wet"].update(p="10"), 'wet.p = "10": expected a number'),
    (lambda d: d["dry"].update(l=True), "dry.l = true: expected a number"),
    (lambda d: d.pop("wet"), 'exactly "dry" and "wet"'),
    (lambda d: d["dry"].update(Ks=-1.0), "FurParams.Ks = -1"),
]


@pytest.mark.parametrize(
    "cmd,case", spread(PARAMS), ids=lambda v: v[1] if isinstance(v, tuple) else v
)
def test_params_files(files, capsys, cmd, case):
    change, needle = case
    (files / "bad.json").write_text(_params_text(change))
    refused(capsys, files, argv(cmd, files, params=str(files / "bad.json")), "bad.json", needle)


@pytest.mark.parametrize("cmd", ("render", "fit"))
def test_params_file_in_a_scene_and_invalid_utf8(files, capsys, cmd):
    (files / "bad.json").write_bytes(b'{"dry": "\xc3\x28"}')
    refused(capsys, files, argv(cmd, files, params=str(files / "bad.json")), "not UTF-8")
    (files / "bad.json").write_text(_params_text(lambda d: d["dry"].update(Kd=3e38)))
    (files / "ps.toml").write_text(SCENE + '[fur]\nparams = "bad.json"\n')
    refused(capsys, files, argv(cmd, files, scene=str(files / "ps.toml")), "[fur] params", "Kd")


# -- 4. output paths ---------------------------------------------------------------------------

OUTPUT_COMMANDS = ("render", "animate", "calibrate", "fit", "fit-batch")
_EXT = {"render": ".png", "animate": ".gif", "calibrate": ".json"}
FILE_OUTPUTS = {
    "empty": (lambda d: "", "empty file name"),
    "missing-folder": (lambda d: str(d / "nodir" / "x.EXT"), "does not exist"),
    "existing-folder": (lambda d: (d / "o").mkdir() or str(d / "o"), "is an existing folder"),
    "trailing-slash": (lambda d: str(d / "newdir") + "/", "ends in '/'"),
    "extension": (lambda d: str(d / "o.txt"), "the extension decides the format"),
}
FOLDER_OUTPUTS = {
    "empty": (lambda d: "", "empty folder name"),
    "a-file": (lambda d: str(put(d / "f", "x")), "exists and is not a folder"),
    "under-a-file": (lambda d: str(put(d / "f", "x") / "sub"), "f is not a folder"),
}


@pytest.mark.parametrize("cmd", ("render", "animate", "calibrate"))
@pytest.mark.parametrize("case", FILE_OUTPUTS)
def test_file_output_paths(files, capsys, cmd, case):
    make, needle = FILE_OUTPUTS[case]
    out = make(files).replace(".EXT", _EXT[cmd])
    refused(capsys, files, argv(cmd, files, out=out), "--out", needle)


@pytest.mark.parametrize("cmd", ("fit", "fit-batch"))
@pytest.mark.parametrize("case", FOLDER_OUTPUTS)
def test_folder_output_paths(files, capsys, cmd, case):
    make, needle = FOLDER_OUTPUTS[case]
    refused(capsys, files, argv(cmd, files, out=make(files)), "--out", needle)


@pytest.mark.skipif(ROOT, reason="root writes into read-only folders")
@pytest.mark.parametrize("cmd", OUTPUT_COMMANDS)
def test_output_in_a_read_only_folder(files, capsys, cmd):
    ro = files / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        out = str(ro / ("x" if cmd.startswith("fit") else {"animate": "x.gif"}.get(cmd, "x.png")))
        if cmd == "calibrate":
            out = str(ro / "x.json")
        refused(capsys, files, argv(cmd, files, out=out), "not writable")
    finally:
        ro.chmod(0o755)


def test_linear_needs_npy_and_jpg_is_jpeg(files, capsys):
    refused(capsys, files, argv("render", files, extra=["--linear", str(files / "o.lin")]), ".lin")
    refused(
        capsys,
        files,
        argv("animate", files, extra=["--sheet", str(files / "s.gif")]),
        "--sheet",
        "extension",
    )


# -- 5. an output that is an input (by resolved path, by inode) -------------------------------


def _inputs_as_outputs(d):
    """The issue's examples and their hard-link/symlink variants: (argv, needle)."""
    Image.fromarray(np.full((4, 4, 3), 200, np.uint8)).save(d / "tex.png")
    (d / "tex.toml").write_text(SCENE + '[mesh]\nalbedo = "tex.png"\n')
    os.link(d / "s.toml", d / "hard.png")  # the scene file under an image name (same inode)
    os.symlink(d / "photo.png", d / "dry.json")  # the photograph under a .json name
    os.makedirs(d / "fo")
    jaxfur.preset("dog").save(d / "fo" / "params.json")  # a refit in place: --start is there
    never = "an input is never overwritten"
    return {
        "render-out-scene": (argv("render", d, out=str(d / "s.toml")), "extension"),
        "render-out-scene-inode": (argv("render", d, out=str(d / "hard.png")), never),
        "render-out-albedo": (
            argv("render", d, scene=str(d / "tex.toml"), out=str(d / "tex.png")),
            never,
        ),
        "animate-sheet-scene": (argv("animate", d, extra=["--sheet", str(d / "hard.png")]), never),
        "animate-sheet-out": (argv("animate", d, extra=["--sheet", str(d / "o.gif")]), "extension"),
        "calibrate-out-dry": (
            ["calibrate", "--dry", str(d / "dry.json"), "--wet", str(d / "wet.png")]
            + ["--box", "0,0,8,8", "--out", str(d / "dry.json")],
            never,
        ),
        "fit-out-start": (
            argv("fit", d, params=str(d / "fo" / "params.json"), out=str(d / "fo")),
            never,
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "render-out-scene",
        "render-out-scene-inode",
        "render-out-albedo",
        "animate-sheet-scene",
        "animate-sheet-out",
        "calibrate-out-dry",
        "fit-out-start",
    ],
)
def test_outputs_never_overwrite_inputs(files, capsys, case):
    a, needle = _inputs_as_outputs(files)[case]
    refused(capsys, files, a, needle)


def test_two_outputs_are_the_same_file(files, capsys):
    a = argv("render", files, out=str(files / "o.png"), extra=["--linear", str(files / "o.npy")])
    os.symlink(files / "o.png", files / "o.npy")
    refused(capsys, files, a, "are the same file")


# -- 6. images over their limit, 7. budgets ---------------------------------------------------


@pytest.mark.parametrize("side", [12000, 30000])
@pytest.mark.parametrize("key", ["albedo", "tangent_map", "wetness_map"])
def test_huge_texture_is_refused_before_decoding(files, capsys, side, key):
    png_declaring(files / "big.png", side, side)
    (files / "tq.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n"
    )
    (files / "big.toml").write_text(SCENE + f'[mesh]\npath = "tq.obj"\n{key} = "big.png"\n')
    line = refused(capsys, files, argv("render", files, scene=str(files / "big.toml")), "big.png")
    assert f"declares {side}x{side}" in line and "--max-pixels" in line


def test_huge_target_mask_and_photo(files, capsys):
    png_declaring(files / "big.png", 30000, 30000)
    fit = argv("fit", files)
    fit[fit.index("--target") + 1] = f"{files / 'big.png'}:fu=0"
    refused(capsys, files, fit, "big.png", "is 30000x30000, expected 32x24")
    refused(capsys, files, argv("fit", files, extra=["--mask", str(files / "big.png")]), "--mask")
    cal = argv("calibrate", files)
    cal[cal.index("--dry") + 1] = str(files / "big.png")
    cal[cal.index("--box") + 1] = "0,0,10,10"
    refused(capsys, files, cal, "--dry", "declares 30000x30000", "for a photograph")


def test_max_pixels_lowers_and_raises_the_limit(files, capsys, monkeypatch):
    Image.fromarray(np.full((40, 40, 3), 9, np.uint8)).save(files / "tex.png")
    (files / "tq.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n"
    )
    (files / "t.toml").write_text(SCENE + '[mesh]\npath = "tq.obj"\nalbedo = "tex.png"\n')
    a = argv("render", files, scene=str(files / "t.toml"), extra=["--max-pixels", "1000"])
    refused(capsys, files, a, "declares 40x40 = 1,600 pixels", "limit of 1,000 pixels")
    monkeypatch.setenv("JAXFUR_MAX_PIXELS", "1000")
    refused(capsys, files, argv("parity", files, scene=str(files / "t.toml")), "declares 40x40")
    monkeypatch.setenv("JAXFUR_MAX_PIXELS", "many")
    refused(capsys, files, argv("parity", files, scene=str(files / "t.toml")), "JAXFUR_MAX_PIXELS")


@pytest.mark.parametrize("cmd", ("render", "parity", "animate", "preview"))
def test_samples_beyond_the_gl_texture_size(files, capsys, cmd):
    from jaxfur.cli._util import gl_max_texture

    side = gl_max_texture() // 8 + 1  # llvmpipe: 2049 x ssaa 8 = 16392 > 16384
    (files / "big.toml").write_text(f"[camera]\nwidth = {side}\nheight = 8\n")
    a = argv(cmd, files, scene=str(files / "big.toml"), extra=["--ssaa", "8"])
    refused(capsys, files, a, "OpenGL maximum texture size", "lower")


@pytest.mark.parametrize("cmd", SCENE_COMMANDS)
def test_memory_budget_says_what_to_lower(files, capsys, monkeypatch, cmd):
    monkeypatch.setenv("JAXFUR_MAX_MEMORY", "300M")  # below the base of any run
    line = refused(capsys, files, argv(cmd, files), "of memory, more than the 0.3 GB allowed")
    assert "lower" in line and "JAXFUR_MAX_MEMORY" in line


def test_memory_estimate_of_the_issues_examples(monkeypatch):
    """8192x8192 (the issue's RESOURCE_EXHAUSTED) and animate --frames 240 at 512x384 (9.1 GB
    peak before streaming): the estimates, and the refusal with 16 GB allowed."""
    from jaxfur.cli._render import sheet_grid
    from jaxfur.io import BudgetError, check_memory, render_bytes

    need = render_bytes(8192 * 8192, 2 * 8192 * 8192)
    assert need > 20 * 2**30  # measured 246 B a sample at 33.5 M samples (8.7 GB peak)
    monkeypatch.setenv("JAXFUR_MAX_MEMORY", "16G")
    with pytest.raises(BudgetError, match="lower --width"):
        check_memory(need, "render 8192x8192", "--width/--height")
    cols, rows = sheet_grid(240, 512)
    assert (cols, rows) == (8, 30)  # 4096 px wide, wrapped into rows
    held = 240 * 512 * 384 + 3 * cols * 512 * rows * 2 * 384
    assert render_bytes(512 * 384, 3 * 512 * 384, held) < 1.5e9  # streamed: ~1 GB, not 9.1


# -- 8. fit and fit-batch: everything checked before solving ----------------------------------


def test_fit_checks_before_solving(files, capsys):
    refused(capsys, files, argv("fit", files) + ["--params", "Kd,foo"], "'foo' cannot be fitted")
    refused(
        capsys, files, argv("fit", files, extra=["--truth", str(files / "nope.json")]), "--truth"
    )
    refused(capsys, files, argv("fit", files, extra=["--mask", str(files / "s.toml")]), "--mask")
    (files / "black.png").write_bytes(b"")
    Image.fromarray(np.zeros((H, W), np.uint8)).save(files / "black.png")
    refused(capsys, files, argv("fit", files, extra=["--mask", str(files / "black.png")]), "black")
    small = files / "small.npy"
    np.save(small, np.zeros((3, 4, 4), np.float32))
    a = argv("fit", files)
    a[a.index("--target") + 1] = f"{small}:fu=0"
    refused(capsys, files, a, "small.npy", "(3, 4, 4), expected (3, 24, 32)")


@pytest.mark.parametrize(
    "entry,needle",
    [
        ("truth = 5\n", "fit[0].truth = 5: expected a parameter JSON file name"),
        ('truth = "nope.json"\n', "fit a: truth"),
        ('truth = "s.toml"\n', "not valid JSON"),
        ("scene = 5\n", "fit[0].scene = 5"),
        ("name = 5\n", "fit[0].name = 5"),
    ],
)
def test_fit_batch_manifest_checked_before_solving(files, capsys, entry, needle):
    text = '[[fit]]\nname = "a"\nscene = "s.toml"\ntargets = ["t.npy:fu=0"]\n'
    key = entry.split(" ")[0]
    lines = [x for x in text.splitlines() if not x.startswith(key + " ")]
    (files / "m.toml").write_text("\n".join(lines[:1] + [entry.strip()] + lines[1:]) + "\n")
    refused(capsys, files, argv("fit-batch", files), needle)


def test_fit_batch_outputs_checked_before_solving(files, capsys):
    (files / "bo").mkdir()
    (files / "bo" / "a").write_text("a file where fit a's folder goes")
    refused(capsys, files, argv("fit-batch", files), "bo/a", "not a folder")


# -- 9. one-line argument errors ----------------------------------------------------------------


@pytest.mark.parametrize("cmd", ALL_COMMANDS)
def test_argparse_errors_are_one_line(files, capsys, cmd):
    line = refused(capsys, files, argv(cmd, files) + ["--no-such-option"], "unrecognized")
    assert line.startswith("jaxfur") and "--help" in line


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--ssaa", "3"], "invalid choice: 3"),
        (["--fu", "nan"], "--fu nan: outside [0, 1]"),
        (["--preset", "wolf"], "--preset 'wolf': unknown preset"),
        (["--preset", "tiger", "--params", "p.json"], "choose one"),
    ],
)
def test_option_values(files, capsys, args, needle):
    args = [str(files / a) if a == "p.json" else a for a in args]
    refused(capsys, files, argv("render", files, extra=args), needle)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--texture-sigma", "-1"], "--texture-sigma -1.0: expected a value > 0"),
        (["--texture-sigma", "inf"], "--texture-sigma inf"),
        (["--texture-sigma", "3", "--space", "linear"], "needs the lab loss space"),
        (["--texture-sigma", "3", "--target-kind", "render"], "(the loss space is linear)"),
        (["--pool", "3"], "argument --pool: invalid choice: 3 (choose from 1, 2, 4, 8)"),
        (["--pool", "8", "--blur", "2"], "--pool 8 with --blur 2.0: choose one way to average"),
        (["--prior", "flat"], "argument --prior: invalid choice: 'flat'"),
        (["--prior", "thesis", "--solver", "bfgs"], "--prior thesis with --solver bfgs: only"),
    ],
)
def test_fit_option_values(files, capsys, args, needle):
    refused(capsys, files, argv("fit", files, extra=args), needle)


# -- 10. work that runs: a failed fit leaves no stale params.json ---------------------------


@pytest.mark.extensive  # a not-converged fit writes params.json: test_cli_fit.py (default)
def test_a_failed_fit_replaces_an_earlier_params_json(files, capsys):
    """Every fit writes its params.json (issue 11.3), converged or not: an earlier run's is
    replaced, never left to read as this run's, and the report says it did not converge."""
    out = files / "fo"
    out.mkdir()
    jaxfur.preset("dog").save(out / "params.json")  # an earlier, successful run
    (out / "report.json").write_text('{"converged": true}')
    # one gradient step from the default (the cheapest solver to compile): not converged
    assert main(argv("fit", files, extra=["--solver", "gd"])) == 1
    report = json.loads((out / "report.json").read_text())
    assert report["converged"] is False and (out / "loss.png").exists()
    assert jaxfur.WetDry.load(out / "params.json").to_dict() == report["params"]
    names = sorted(p.name for p in out.iterdir())  # no temporary
    assert names == sorted(["compare_0.png", "loss.png", "params.json", "report.json",
                            "residual_0.png"])  # fmt: skip
    capsys.readouterr()


# -- 11. Ctrl-C: exit 130, no traceback, no partial output, no crash (fresh processes) -------


def _interrupted(d, args, delay, wait_for=None):
    """Run ``python -m jaxfur.cli args`` in ``d``; SIGINT ``delay`` s after start (or after
    ``wait_for`` shows on stderr). Returns (exit code, stderr)."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    env.pop("XLA_FLAGS", None)
    p = subprocess.Popen(
        [sys.executable, "-m", "jaxfur.cli", *args],
        cwd=d,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    err = b""
    if wait_for is not None:
        os.set_blocking(p.stderr.fileno(), False)
        t0 = time.time()
        while wait_for.encode() not in err and p.poll() is None and time.time() - t0 < 300:
            err += p.stderr.read() or b""
            time.sleep(0.05)
        os.set_blocking(p.stderr.fileno(), True)
    time.sleep(delay)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    rest = p.communicate(timeout=600)[1]
    return p.returncode, (err + rest).decode(errors="replace")


def _clean_stop(rc, err, d, before, outputs):
    tail = err[-800:]
    assert rc in (130, 0, 1), f"exit {rc} (a negative code is death by a signal):\n{tail}"
    assert "Traceback" not in err and "Fatal Python error" not in err, tail
    after = snapshot(d)
    new = {k for k in after if k not in before}
    if rc == 130:  # interrupted: nothing of this run is left
        lines = [x for x in err.replace("\r", "\n").splitlines() if x.strip()]
        assert lines[-1].startswith("jaxfur") and "interrupted" in lines[-1], tail
        assert not new or "kept" in lines[-1], (new, tail)  # kept: written in full first
    else:  # it finished before the signal: the outputs are complete
        assert set(outputs) <= new, (new, err)
    assert {k: after[k] for k in before} == before  # inputs untouched


@pytest.mark.extensive
@pytest.mark.parametrize("delay", [1.0, 2.5, 4.0, 6.0])  # from import and compile to work
@pytest.mark.parametrize(
    "cmd,extra,outputs",
    [
        ("render", ["--strip", "8", "--width", "256", "--height", "192"], ["o.png"]),
        ("animate", ["--frames", "40", "--backend", "jax"], ["o.gif", "o_sheet.png"]),
        ("fit", ["--solver", "adam", "--max-steps", "10000"], ["fo", "fo/report.json"]),
        ("fit-batch", ["--solver", "adam", "--max-steps", "10000"], ["bo", "bo/batch.json"]),
    ],
)
def test_sigint_at_any_time(files, cmd, extra, outputs, delay):
    a = argv(cmd, files) + extra
    if cmd == "render":
        a = [x for x in a if x not in ("--scene", str(files / "s.toml"))]
    before = snapshot(files)
    rc, err = _interrupted(files, a, delay)
    _clean_stop(rc, err, files, before, outputs)


@pytest.mark.extensive
@pytest.mark.parametrize("cmd", ["fit", "fit-batch"])
def test_sigint_between_solver_steps(files, cmd):
    a = argv(cmd, files, extra=["--solver", "adam", "--max-steps", "10000"])
    before = snapshot(files)
    rc, err = _interrupted(files, a, 0.5, wait_for=f"{cmd} [adam] [")
    assert rc == 130, err[-800:]
    _clean_stop(rc, err, files, before, [])
