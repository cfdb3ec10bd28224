"""The built-in textures baked ahead in a process of their own (``scene._prebake``): what it
predicts a scene wears is what ``load_scene`` bakes, what it writes is what the command
would have baked, and a stopped bake leaves no partial entry."""

import os
import time

import numpy as np
import pytest

from jaxfur.io._cache import caching, read_cached
from jaxfur.scene import _builtin, _file, _prebake
from jaxfur.scene._file import scene_from_dict

SIZE = {"camera": {"width": 8, "height": 6}}
DICTS = {
    "default": {},
    "preset": {"fur": {"preset": "tiger"}},
    "preset without a texture": {"fur": {"preset": "dog"}},
    "albedo": {"mesh": {"albedo": "dalmatian"}, "fur": {"preset": "tiger"}},
    "combs": {"mesh": {"tangent_map": "combs"}},
    "flow": {"mesh": {"tangent_map": "flow"}, "fur": {"comb": [0.0, -1.0, 0.0]}},
    "comb": {"fur": {"comb": [0.0, -1.0, 0.0]}},
    "albedo file": {"mesh": {"albedo": "a.png"}},
    "mesh file": {"mesh": {"path": "m.obj"}},
    "sun": {"mesh": {"drying_map": "sun", "sun": [0.3, 1, -0.4], "wetness_map": "height"}},
    "sun, default": {"mesh": {"drying_map": "sun"}},
}


@pytest.mark.parametrize("preset", [None, "black_dachshund", "basset"])
@pytest.mark.parametrize("name", list(DICTS))
def test_the_prediction_is_what_load_scene_bakes(name, preset, monkeypatch, tmp_path):
    baked = []

    def albedo(breed):
        baked.append(f"albedo-{breed}")
        return _builtin.atlas_placeholder(breed)

    def tangent():
        baked.append("tangent")
        return _builtin.atlas_placeholder()

    def vertex_map(kind, mesh, sun):
        if kind != "height":  # not kept: computed where it is used
            baked.append(kind + ("" if kind == "rain" else "@" + ",".join(map(repr, sun))))
        return np.zeros(len(mesh.positions), np.float32)

    monkeypatch.setattr(_file, "builtin_albedo", albedo)
    monkeypatch.setattr(_file, "builtin_tangent_map", tangent)
    monkeypatch.setattr(_file, "vertex_map", vertex_map)
    d = {**DICTS[name], **SIZE}
    predicted = _prebake.textures_needed(d, preset)
    if "albedo file" in name or "mesh file" in name:  # files it does not read
        assert "albedo-" not in " ".join(predicted)
        if "mesh file" in name:
            assert predicted == ()
        return
    scene_from_dict(d, "t", str(tmp_path), preset=preset)
    assert sorted(predicted) == sorted(baked)


def test_the_process_writes_what_the_command_bakes(tmp_path):
    """The default scene's two textures, in the cache, equal to the bit to the bake."""
    _prebake.start([None], tmp_path)
    _prebake.wait()
    with caching(tmp_path):
        brown = "brown_dachshund"
        for name, bake in (
            (f"albedo-{brown}", lambda: _builtin.builtin_albedo.__wrapped__(brown)),
            ("tangent", lambda: _builtin.builtin_tangent_map.__wrapped__()),
        ):
            key = f"{name}-{_builtin.ATLAS_SIZE}-{_builtin._bake_digest()}"
            hit = read_cached("atlas", key, ("texture",))
            assert hit is not None, name
            fresh = bake()  # read back from the cache too: compare with a bake without one
            with caching(None):
                own = bake()
            np.testing.assert_array_equal(hit["texture"], own)
            np.testing.assert_array_equal(fresh, own)


def test_a_stopped_bake_leaves_no_partial_entry(tmp_path):
    for delay in (0.0, 0.4):
        folder = tmp_path / str(delay)
        _prebake.start([None], folder)
        time.sleep(delay)
        _prebake.stop()
        for _, _, files in os.walk(folder):
            for f in files:  # complete entries only, no temporary file (".name.xyz.tmp.npz")
                assert f.endswith(".npz") and ".tmp" not in f and not f.startswith("."), f
    _prebake.wait()  # nothing runs: a no-op


def test_no_folder_no_process(tmp_path):
    _prebake.start([None], None)
    assert _prebake._child is None
