"""The output layer: paths checked before any work, never an input or another output,
atomic writes whose temporary ends in the final suffix and never stays behind."""

import os

import numpy as np
import pytest
from PIL import Image

from jaxfur.io import (
    IMAGE_FORMATS,
    NPY_FORMATS,
    OutputError,
    check_outputs,
    on_create,
    output_file,
    output_folder,
    read_json,
    recording_inputs,
    remove_stale,
    write_atomic,
    write_gif,
    write_image,
    write_json,
    write_npy,
)


def test_output_file_checks(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("x")
    cases = {
        "": "--out: empty file name",
        str(tmp_path / "d"): "is an existing folder",
        str(tmp_path / "new") + "/": "ends in '/'",
        str(tmp_path / "no" / "x.png"): f"folder {tmp_path / 'no'} does not exist",
        str(tmp_path / "f" / "x.png"): f"{tmp_path / 'f'} is not a folder",
        str(tmp_path / "x.PNG.txt"): "the extension decides the format; .txt is not one of",
        str(tmp_path / "x"): "no extension is not one of",
    }
    for path, message in cases.items():
        with pytest.raises(OutputError, match=None) as e:
            output_file(path, "--out", IMAGE_FORMATS)
        assert message in str(e.value), str(e.value)
    o = output_file(str(tmp_path / "x.JPG"), "--out", IMAGE_FORMATS)
    assert o.format == "JPEG"
    assert sorted(os.listdir(tmp_path)) == ["d", "f"]  # checking creates nothing


def test_an_output_is_never_an_input(tmp_path):
    (tmp_path / "s.json").write_text("{}")
    os.link(tmp_path / "s.json", tmp_path / "h.png")
    with recording_inputs() as log:
        read_json(tmp_path / "s.json", "--params")
        o = output_file(str(tmp_path / "h.png"), "--out", IMAGE_FORMATS)
        with pytest.raises(OutputError, match=r"is the input .*s.json \(--params\)"):
            check_outputs([o], log)
        with pytest.raises(OutputError, match="an input is never overwritten"):  # at write time
            write_image(str(tmp_path / "h.png"), np.zeros((2, 2, 3), np.uint8))
        folder = output_folder(str(tmp_path), "--out", ["s.json"])
        with pytest.raises(OutputError, match="is the input"):
            check_outputs([folder], log)
    assert (tmp_path / "s.json").read_text() == "{}"
    a = output_file(str(tmp_path / "a.png"), "--out", IMAGE_FORMATS)
    os.symlink(tmp_path / "a.png", tmp_path / "b.png")
    b = output_file(str(tmp_path / "b.png"), "--sheet", IMAGE_FORMATS)
    with pytest.raises(OutputError, match="--out .*a.png and --sheet .*b.png are the same file"):
        check_outputs([a, b, None], None)


def test_atomic_write_final_suffix_and_no_leftovers(tmp_path):
    seen = []

    def write(tmp):
        seen.append(os.path.basename(tmp))
        np.save(tmp, np.arange(3))  # np.save appends .npy unless the name ends in it

    write_atomic(tmp_path / "a.npy", write)
    assert seen[0].startswith(".a.npy.") and seen[0].endswith(".tmp.npy")
    assert sorted(os.listdir(tmp_path)) == ["a.npy"]
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.arange(3))

    def fail(tmp):
        with open(tmp, "wb") as f:
            f.write(b"half")
        raise KeyboardInterrupt  # an interrupt mid-write

    with pytest.raises(KeyboardInterrupt):
        write_atomic(tmp_path / "a.npy", fail)
    assert sorted(os.listdir(tmp_path)) == ["a.npy"]  # the old file stays whole
    with pytest.raises(OutputError, match="the writer produced an empty file"):
        write_atomic(tmp_path / "b.npy", lambda tmp: None)
    with pytest.raises(OutputError, match="needs a name ending in .npy"):
        write_npy(tmp_path / "c.lin", np.zeros(2))
    assert sorted(os.listdir(tmp_path)) == ["a.npy"]


def test_formats_by_extension(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    for name, fmt in (("a.png", "PNG"), ("a.jpeg", "JPEG"), ("a.tiff", "TIFF")):
        write_image(tmp_path / name, rgb)
        with Image.open(tmp_path / name) as im:
            assert im.format == fmt
    frames = (Image.fromarray(rgb // (i + 1)) for i in range(3))  # a generator is fine
    write_gif(tmp_path / "a.gif", frames)
    with Image.open(tmp_path / "a.gif") as im:
        assert im.format == "GIF" and im.n_frames == 3
    write_json(tmp_path / "p.json", {"ni": float("inf")})
    assert (tmp_path / "p.json").read_text() == '{\n  "ni": Infinity\n}\n'
    assert output_file(str(tmp_path / "x.npy"), "--linear", NPY_FORMATS).format == "NPY"


def test_folders_created_only_when_written_and_reported(tmp_path):
    out = output_folder(str(tmp_path / "a" / "b"), "--out", ["params.json"])
    assert not (tmp_path / "a").exists()
    created = []
    with on_create(created.append):
        out.create()
        write_json(out.file("params.json"), {})
    assert created[0] == str(tmp_path / "a")  # the highest folder made
    assert created[-1] == str(tmp_path / "a" / "b" / "params.json")  # a new output
    assert any(c.endswith(".tmp.json") for c in created)  # its temporary
    remove_stale(out.file("params.json"))
    assert os.listdir(tmp_path / "a" / "b") == []
    remove_stale(out.file("params.json"))  # nothing there: nothing to do
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        output_folder(str(tmp_path / "file"), "--out")
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "report.json").mkdir()
    with pytest.raises(OutputError, match="report.json is a folder"):
        output_folder(str(tmp_path / "o"), "--out", ["report.json"])


def test_images_encoded_apart_are_written_as_write_image_writes_them(tmp_path):
    """``encode_image`` (on a worker thread) then ``write_encoded`` (in order) give the file
    ``write_image`` gives; the extension is checked when encoding, and encoded bytes go only
    to the file they were encoded for."""
    from jaxfur.io._output import encode_image, write_encoded

    rgb = np.random.default_rng(1).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    for name in ("a.png", "a.jpeg"):
        write_image(tmp_path / name, rgb)
        enc = encode_image(tmp_path / ("b" + name[1:]), rgb)
        write_encoded(tmp_path / ("b" + name[1:]), enc)
        assert (tmp_path / name).read_bytes() == (tmp_path / ("b" + name[1:])).read_bytes()
    with pytest.raises(OutputError, match="not an image extension"):
        encode_image(tmp_path / "c.npy", rgb)
    with pytest.raises(OutputError, match="encoded for .*a.png, not this file"):
        write_encoded(tmp_path / "c.png", encode_image(tmp_path / "a.png", rgb))
    assert not (tmp_path / "c.png").exists()
