"""The input layer: every failure is an InputError naming the file; images are checked
against their declared size before decoding; reads are logged by path and inode."""

import os
import struct
import time
import tracemalloc
import zlib

import numpy as np
import pytest
from PIL import Image

from jaxfur.io import (
    BudgetError,
    InputError,
    PixelLimit,
    check_input,
    image_size,
    read_image,
    read_json,
    read_mesh_bytes,
    read_npy,
    read_text,
    read_toml,
    recording_inputs,
)


def _png_declaring(path, w, h):
    def chunk(kind, data):
        c = kind + data
        return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 99))
        + chunk(b"IEND", b"")
    )  # fmt: skip
    return path


def test_path_problems_name_the_file(tmp_path):
    (tmp_path / "d").mkdir()
    os.symlink(tmp_path / "loop", tmp_path / "loop")
    (tmp_path / "f").write_text("x")
    cases = {
        tmp_path / "d": "--scene {}: is a folder, not a file",
        tmp_path / "loop": "--scene {}: symbolic link loop",
        tmp_path / "nope": "--scene {}: file not found",
        tmp_path / "f" / "x": "--scene {}: file not found (a part of the path is not a folder)",
    }
    for path, message in cases.items():
        with pytest.raises(InputError) as e:
            check_input(path, "--scene")
        assert str(e.value) == message.format(path)
    with pytest.raises(InputError, match="empty file name"):
        check_input("", "--scene")
    with pytest.raises(InputError, match="is not a regular file"):
        check_input("/dev/null", "--scene")


def test_size_limits_and_text(tmp_path):
    p = tmp_path / "big.toml"
    p.write_bytes(b"#" * 100)
    with pytest.raises(BudgetError, match="files of this kind are read up to"):
        check_input(p, "", max_bytes=99)
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbfx = 1\n")
    assert read_toml(tmp_path / "bom.toml") == {"x": 1}  # a byte-order mark is dropped
    (tmp_path / "bad.txt").write_bytes(b"ok \xe9 not utf-8")
    with pytest.raises(InputError, match=r"bad.txt: not UTF-8 text \(byte 0xe9 at offset 3\)"):
        read_text(tmp_path / "bad.txt")
    (tmp_path / "x.toml").write_text("a = [\n")
    with pytest.raises(InputError, match=r"x.toml: not valid TOML \(Invalid value"):
        read_toml(tmp_path / "x.toml")
    (tmp_path / "x.json").write_text('{"a": 1,}')
    with pytest.raises(InputError, match="x.json: not valid JSON .* at line 1, column 9"):
        read_json(tmp_path / "x.json")
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(InputError, match="nested too deeply"):
        read_json(tmp_path / "deep.json")


def test_reads_are_logged_by_path_and_inode(tmp_path):
    (tmp_path / "a.json").write_text("{}")
    os.link(tmp_path / "a.json", tmp_path / "b.png")
    os.symlink(tmp_path / "a.json", tmp_path / "c.json")
    with recording_inputs() as log:
        read_json(tmp_path / "a.json", "--params")
        with recording_inputs() as inner:  # nested: the same log
            assert inner is log
    assert [f.what for f in log.files] == ["--params"]
    for other in ("a.json", "b.png", "c.json"):  # same path, same inode, a link to it
        assert log.find(tmp_path / other).path == str(tmp_path / "a.json")
    assert log.find(tmp_path / "new.png") is None
    read_json(tmp_path / "a.json")  # outside a recording: nothing logged, no error


def test_declared_size_is_checked_before_decoding(tmp_path):
    big = _png_declaring(tmp_path / "big.png", 30000, 30000)  # 2.7 GB of pixels, ~150 bytes
    assert image_size(big) == (30000, 30000)
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(BudgetError) as e:
        read_image(big, "--dry", limit=PixelLimit(8192 * 8192, None, "; raise it"))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert str(e.value) == (
        f"--dry {big}: declares 30000x30000 = 900.0 M pixels, over the limit of 67.1 M "
        "pixels; raise it"
    )
    assert peak < 10e6 and time.perf_counter() - t0 < 5  # nothing was decoded
    with pytest.raises(InputError, match="the image is 30000x30000, expected 8x6"):
        read_image(big, "--target", limit=None, size=(8, 6))
    with pytest.raises(BudgetError, match="maximum texture size here is 16384 a side"):
        read_image(_png_declaring(tmp_path / "wide.png", 20000, 2), limit=PixelLimit(10**9, 16384))


def test_image_modes_and_transfer(tmp_path):
    grey = np.arange(24, dtype=np.uint8).reshape(4, 6) * 10
    Image.fromarray(grey).save(tmp_path / "l.png")
    Image.fromarray(grey.astype(np.uint16) * 257).save(tmp_path / "i16.png")
    Image.fromarray(np.dstack([grey] * 3 + [grey])).save(tmp_path / "rgba.png")
    Image.fromarray(grey.astype(np.float32)).save(tmp_path / "f.tif")
    ref = np.repeat((grey / 255.0)[..., None], 3, -1)
    for name in ("l.png", "i16.png", "rgba.png"):  # alpha ignored, 16 bits kept
        a = read_image(tmp_path / name, limit=None)
        assert a.dtype == np.float32 and a.shape == (4, 6, 3)
        np.testing.assert_allclose(a, ref, atol=1e-7)
    # the transfer is applied per code value: here the sRGB decode, by hand (IEC 61966-2-1)
    srgb = read_image(tmp_path / "l.png", limit=None, transfer=lambda v: v**2)
    np.testing.assert_allclose(srgb, ref**2, atol=1e-7)
    with pytest.raises(InputError, match="floating-point images are not read"):
        read_image(tmp_path / "f.tif", limit=None)
    (tmp_path / "trunc.png").write_bytes((tmp_path / "l.png").read_bytes()[:60])
    with pytest.raises(InputError, match="trunc.png: cannot read image"):
        read_image(tmp_path / "trunc.png", limit=None)


def test_npy_shape_from_the_header(tmp_path):
    np.save(tmp_path / "a.npy", np.ones((3, 4, 5), np.float64))
    np.save(tmp_path / "i.npy", np.ones((3, 4, 5), np.int32))
    np.save(tmp_path / "o.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    a = read_npy(tmp_path / "a.npy", shape=(3, 4, 5))
    assert a.dtype == np.float32 and a.shape == (3, 4, 5)
    with pytest.raises(InputError, match=r"array of shape \(3, 4, 5\), expected \(3, 2, 2\)"):
        read_npy(tmp_path / "a.npy", shape=(3, 2, 2))
    with pytest.raises(InputError, match="expected an array of floats"):
        read_npy(tmp_path / "i.npy")
    with pytest.raises(InputError, match="not a readable .npy array"):
        read_npy(tmp_path / "o.npy")  # pickles are never loaded


def test_mesh_files(tmp_path):
    (tmp_path / "m.obj").write_bytes(b"v 0 0 0\n# \xff\n")
    with pytest.raises(InputError, match=r"m.obj: not UTF-8 text \(byte 0xff at offset 10\)"):
        read_mesh_bytes(tmp_path / "m.obj")
    (tmp_path / "m.fbx").write_bytes(b"x")
    with pytest.raises(InputError, match="mesh files end in .obj, .ply, .stl, .off, got .fbx"):
        read_mesh_bytes(tmp_path / "m.fbx")
    (tmp_path / "m.ply").write_bytes(b"ply\n\xff\xfe binary is fine")
    assert read_mesh_bytes(tmp_path / "m.ply")[1] == "ply"
