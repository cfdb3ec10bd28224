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
