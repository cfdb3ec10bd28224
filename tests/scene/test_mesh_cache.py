"""A mesh file read twice in one process is parsed once (one fit's scenes share it)."""

import numpy as np
import pytest

from jaxfur import load_mesh
from jaxfur.io import InputError

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"


def test_the_same_bytes_give_the_same_mesh_read_only(tmp_path):
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    a.write_text(QUAD)
    b.write_text(QUAD)
    m1, m2 = load_mesh(a), load_mesh(b)
    assert m1 is m2  # another path, the same content: parsed once
    assert not m1.positions.flags.writeable  # shared: nobody may change it in place
    with pytest.raises(ValueError):
        m1.positions[0, 0] = 5.0


def test_changed_bytes_are_parsed_again_and_errors_still_name_the_file(tmp_path):
    a = tmp_path / "a.obj"
    a.write_text(QUAD)
    m1 = load_mesh(a)
    a.write_text(QUAD.replace("v 1 1 0", "v 2 2 0"))
    m2 = load_mesh(a)
    assert m2 is not m1 and np.asarray(m2.positions).max() == 2.0
    a.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")  # degenerate: an error, every time
    for _ in range(2):
        with pytest.raises(InputError, match="a.obj.*degenerate"):
            load_mesh(a)


# -- between processes: the arrays kept in a cache folder (jaxfur.io.caching) ------------

SPHERE_ISH = (
    "v 0 0 1\nv 1 0 0\nv 0 1 0\nv -1 0 0\nv 0 -1 0\nv 0 0 -1\n"
    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nvt 0.2 0.8\n"
    "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 1/1 4/4 5/5\nf 1/1 5/5 2/2\n"
    "f 6/6 3/3 2/2\nf 6/6 4/4 3/3\nf 6/6 5/5 4/4\nf 6/6 2/2 5/5\n"
)


def _forget(monkeypatch):
    from jaxfur.scene import _mesh

    monkeypatch.setattr(_mesh, "_PARSED", {})  # as a new process would start
    return _mesh


@pytest.mark.parametrize("need_uvs", [False, True])
def test_a_cached_mesh_is_the_parsed_one_and_is_not_parsed_again(tmp_path, monkeypatch, need_uvs):
    from jaxfur.io import caching

    path = tmp_path / "octa.obj"
    path.write_text(SPHERE_ISH)
    _mesh = _forget(monkeypatch)
    with caching(tmp_path / "cache"):
        parsed = load_mesh(path, need_uvs=need_uvs)
        (entry,) = (tmp_path / "cache" / "mesh").iterdir()
        assert entry.suffix == ".npz" and ("-uv-" in entry.name) == need_uvs
        _forget(monkeypatch)

        def no_parse(*a):
            raise AssertionError("parsed although the cache holds the mesh")

        monkeypatch.setattr(_mesh, "_parse_mesh", no_parse)
        hit = load_mesh(path, need_uvs=need_uvs)
    assert hit is not parsed
    for k in ("positions", "normals", "uvs", "faces"):
        a, b = getattr(parsed, k), getattr(hit, k)
        assert a.dtype == b.dtype and np.array_equal(a, b), k
        assert not b.flags.writeable
    # the octahedron's vertex normals are its vertex directions (area-weighted faces)
    assert np.allclose(hit.normals, hit.positions, atol=1e-6)


def test_a_broken_cache_entry_is_a_miss_and_no_cache_writes_nothing(tmp_path, monkeypatch):
    from jaxfur.io import caching

    path = tmp_path / "octa.obj"
    path.write_text(SPHERE_ISH)
    _forget(monkeypatch)
    load_mesh(path)  # no cache chosen: the library keeps nothing on disk
    assert not (tmp_path / "cache").exists()
    _forget(monkeypatch)
    with caching(tmp_path / "cache"):
        load_mesh(path)
        (entry,) = (tmp_path / "cache" / "mesh").iterdir()
        good = entry.read_bytes()
        for broken in (b"", good[: len(good) // 2], b"not a zip file at all"):
            entry.write_bytes(broken)
            _forget(monkeypatch)
            m = load_mesh(path)  # parsed again, and the entry rewritten whole
            assert m.positions.shape == (6, 3) and entry.read_bytes() == good
