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
