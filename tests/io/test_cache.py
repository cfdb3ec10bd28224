"""The cache folder: entries round-trip, anything unreadable is a miss, nothing without a
folder, and a folder that cannot be written is skipped, not an error."""

import os

import numpy as np

from jaxfur.io import caching
from jaxfur.io._cache import cache_folder, read_cached, user_cache, write_cached


def test_entries_round_trip_only_inside_caching(tmp_path):
    a = {"x": np.arange(6, dtype=np.float32).reshape(2, 3), "f": np.array([1, 2], np.uint32)}
    assert cache_folder() is None and not write_cached("k", "e", a)
    with caching(tmp_path):
        assert cache_folder() == os.fspath(tmp_path)
        assert read_cached("k", "e", ("x", "f")) is None  # not there yet
        assert write_cached("k", "e", a)
        b = read_cached("k", "e", ("x", "f"))
        assert read_cached("k", "e", ("x",)) is None  # other names: not this entry
        with caching(None):
            assert read_cached("k", "e", ("x", "f")) is None
    assert cache_folder() is None
    assert all(np.array_equal(a[n], b[n]) and a[n].dtype == b[n].dtype for n in a)
    assert [p.name for p in (tmp_path / "k").iterdir()] == ["e.npz"]  # no temporary left


def test_an_unwritable_cache_is_skipped(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with caching(blocker):  # its kind folder cannot be made under a file
        assert not write_cached("k", "e", {"x": np.zeros(2)})
        assert read_cached("k", "e", ("x",)) is None


def test_user_cache_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert user_cache() == os.path.join(str(tmp_path), "jaxfur")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert user_cache() == os.path.join(os.path.expanduser("~"), ".cache", "jaxfur")


def test_bytes_entries_round_trip_and_misses(tmp_path):
    from jaxfur.io._cache import read_cached_bytes, write_cached_bytes

    assert read_cached_bytes("b", "e", tmp_path) is None
    assert write_cached_bytes("b", "e", b"\x00payload", tmp_path)
    assert read_cached_bytes("b", "e", tmp_path) == b"\x00payload"
    assert [p.name for p in (tmp_path / "b").iterdir()] == ["e.bin"]  # no temporary left
    (tmp_path / "b" / "d.bin").mkdir()  # not a file: a miss, and not written over
    assert read_cached_bytes("b", "d", tmp_path) is None
    assert not write_cached_bytes("b", "d", b"x", tmp_path)
    assert read_cached_bytes("b", "e") is None  # no folder given, none chosen


def test_trim_removes_the_least_recently_used(tmp_path):
    from jaxfur.io._cache import read_cached_bytes, trim_cache, write_cached_bytes

    for i, name in enumerate("abcd"):
        write_cached_bytes("p", name, bytes(100), tmp_path)
        os.utime(tmp_path / "p" / f"{name}.bin", (1000 + i, 1000 + i))  # a oldest, d newest
    assert read_cached_bytes("p", "a", tmp_path) is not None  # a used now: the newest
    (tmp_path / "p" / "keep.npz").write_bytes(bytes(1000))  # not a .bin entry: left alone
    assert trim_cache("p", 250, tmp_path) == 2
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["a.bin", "d.bin", "keep.npz"]
    assert trim_cache("p", 250, tmp_path) == 0


def test_an_entry_outlives_an_interrupted_command(tmp_path):
    """A cache entry is complete once renamed: only its temporary file is reported to
    ``on_create`` (what a forced stop removes), so an interrupted command leaves the next one
    its compiled programs and baked textures; an output file is reported itself."""
    from jaxfur.io._cache import write_cached_bytes
    from jaxfur.io._output import on_create, write_json

    created = []
    with on_create(created.append):
        assert write_cached_bytes("programs", "k", b"xyz", tmp_path)
        write_json(tmp_path / "out.json", {})
    entry = str(tmp_path / "programs" / "k.bin")
    assert os.path.exists(entry) and entry not in created
    assert any(c.endswith(".tmp.bin") for c in created)  # its temporary is
    assert str(tmp_path / "out.json") in created
