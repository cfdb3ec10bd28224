"""The built-in scene's defaults (hair-flow tangent map, rain wetness map, breed texture
of the preset) and the preset override that swaps texture and parameters together."""

import numpy as np
import pytest

import jaxfur
from jaxfur.scene import SceneError, load_scene, vertex_map
from jaxfur.scene._builtin import builtin_albedo, builtin_mesh, builtin_tangent_map


def _scene(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtin_defaults_are_the_flow_the_rain_and_the_presets_breed():
    sc = load_scene(None)
    mesh = builtin_mesh("dachshund")
    assert sc.tangent_map is builtin_tangent_map()
    np.testing.assert_array_equal(sc.wetness_map, vertex_map("rain", mesh))
    assert sc.drying_map is None  # SPEC 5.2: the inverted wetness map
    assert sc.albedo is builtin_albedo("brown_dachshund")
    np.testing.assert_array_equal(sc.mesh.combs, mesh.combs)  # the flow, per vertex
    assert 0 < sc.camera.near < sc.camera.far < 10  # clip planes fitted to the dog


def test_comb_replaces_the_default_tangent_map(tmp_path):
    sc = load_scene(_scene(tmp_path, "[fur]\ncomb = [-1.0, 0.0, 0.0]\n"))
    assert sc.tangent_map is None
    np.testing.assert_array_equal(sc.mesh.combs, np.tile([[-1.0, 0, 0]], (len(sc.mesh.combs), 1)))


@pytest.mark.parametrize(
    "name,texture",
    [
        ("black_dachshund", "black_dachshund"),
        ("black_wet_dachshund", "black_dachshund"),
        ("dog", "brown_dachshund"),
        ("tiger", "tiger"),
    ],
)
def test_preset_override_swaps_texture_and_parameters(tmp_path, name, texture):
    p = _scene(tmp_path, '[fur]\npreset = "dalmatian"\n')
    sc = load_scene(p, preset=name)
    assert sc.albedo is builtin_albedo(texture)
    truth = jaxfur.preset(name)
    for f in ("Ks", "Kd", "rho_reflect"):
        assert float(getattr(sc.fur.wet, f)) == float(getattr(truth.wet, f))


def test_preset_override_keeps_a_texture_the_scene_names(tmp_path):
    p = _scene(tmp_path, '[mesh]\nalbedo = "tiger"\n[fur]\nparams = "missing.json"\n')
    sc = load_scene(p, preset="black_wet_dachshund")  # params are replaced, not read
    assert sc.albedo is builtin_albedo("tiger")
    assert float(sc.fur.wet.Ks) == pytest.approx(0.4)
    with pytest.raises(SceneError, match="preset 'wolf': unknown"):
        load_scene(p, preset="wolf")


def _obj(tmp_path):
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")


@pytest.mark.parametrize(
    "lines,match",
    [
        ('albedo = "tiger"', 'albedo = "tiger" is built in for the built-in mesh only'),
        ('tangent_map = "flow"', 'tangent_map = "flow" is built in for the built-in mesh only'),
        ("sun = [0.0, 1.0, 0.0]", 'sun is for drying_map = "sun"'),
    ],
)
def test_named_textures_of_the_builtin_only(tmp_path, lines, match):
    _obj(tmp_path)
    with pytest.raises(jaxfur.io.InputError, match=match):
        load_scene(_scene(tmp_path, f'[mesh]\npath = "tri.obj"\n{lines}\n'))


def test_named_maps_work_on_mesh_files(tmp_path):
    _obj(tmp_path)
    sc = load_scene(_scene(tmp_path, '[mesh]\npath = "tri.obj"\nwetness_map = "height"\n'))
    np.testing.assert_allclose(sc.wetness_map, [1.0, 1.0, 0.0])  # the top wets first
    assert sc.fu == 0.0 and sc.tangent_map is None


@pytest.mark.parametrize("which", ["albedo", "tangent"])
def test_atlas_textures_kept_in_a_cache_folder_are_the_baked_ones(tmp_path, monkeypatch, which):
    from jaxfur.io import caching
    from jaxfur.scene import _builtin

    size = 32  # the bake is the same code at any size; small for speed
    bake = {
        "albedo": lambda: _builtin.builtin_albedo.__wrapped__("dalmatian", size),
        "tangent": lambda: _builtin.builtin_tangent_map.__wrapped__(size),
    }[which]
    baked = bake()  # no cache folder: nothing kept
    assert not (tmp_path / "c").exists()
    with caching(tmp_path / "c"):
        assert np.array_equal(bake(), baked)
        (entry,) = (tmp_path / "c" / "atlas").iterdir()
        assert entry.name.startswith(which) and f"-{size}-" in entry.name

        def no_bake(*a, **k):
            raise AssertionError("baked although the cache holds the texture")

        monkeypatch.setattr(_builtin, "breed_albedo", no_bake)
        monkeypatch.setattr(_builtin, "bake_tangent_map", no_bake)
        hit = bake()
        assert np.array_equal(hit, baked) and hit.dtype == np.float32
        assert not hit.flags.writeable
        # a changed baker (another digest) does not read the old entry
        monkeypatch.setattr(_builtin, "_bake_digest", lambda: "0" * 16)
        with pytest.raises(AssertionError, match="baked although"):
            bake()


@pytest.mark.parametrize("name", ["rain", "sun"])
def test_vertex_maps_kept_in_a_cache_folder_are_the_computed_ones(tmp_path, monkeypatch, name):
    import dataclasses

    from jaxfur.io import caching
    from jaxfur.scene import _builtin

    _obj(tmp_path)
    mesh = load_scene(_scene(tmp_path, '[mesh]\npath = "tri.obj"\n')).mesh
    made = vertex_map(name, mesh)  # no cache folder: nothing kept
    with caching(tmp_path / "c"):
        assert np.array_equal(vertex_map(name, mesh), made)
        (entry,) = (tmp_path / "c" / "vertex_maps").iterdir()
        assert entry.name.startswith(name + "-")

        def no_map(*a, **k):
            raise AssertionError("computed although the cache holds the map")

        monkeypatch.setattr(_builtin, "_vertex_map", no_map)
        hit = vertex_map(name, mesh)
        assert np.array_equal(hit, made) and hit.dtype == np.float32
        # another mesh, another sun or a changed baker does not read the entry
        moved = dataclasses.replace(mesh, positions=mesh.positions * np.float32(2))
        for call in (
            lambda: vertex_map(name, moved),
            lambda: vertex_map(name, mesh, sun=(0.0, 1.0, 1.0)),
        ):
            with pytest.raises(AssertionError, match="computed although"):
                call()
        monkeypatch.setattr(_builtin, "_bake_digest", lambda: "0" * 16)
        with pytest.raises(AssertionError, match="computed although"):
            vertex_map(name, mesh)
        # a damaged entry (values outside [0, 1]) is a miss
        monkeypatch.undo()
        np.savez(entry, map=np.full(made.shape, 2.0, np.float32))
        assert np.array_equal(vertex_map(name, mesh), made)


def test_combed_tangents_replace_the_flow_map_and_follow_the_lift(tmp_path):
    """``[mesh] tangent_map = "combs"``: no map; the G-buffer combs each pixel with the
    built-in mesh's per-vertex hair flow, lifted by ``[fur] lift`` (SPEC 4), so the lift
    stands the hairs off the skin, where the flow map (which the shading decodes in place
    of the combed tangent) keeps them flat whatever the lift."""
    from jaxfur.render import scene_gbuffer

    def tilt(text):
        sc = load_scene(_scene(tmp_path, "[camera]\nwidth = 48\nheight = 36\n" + text))
        gb = scene_gbuffer(sc)
        m = np.asarray(gb.mask, bool)
        t = gb.tangent
        if gb.tangent_map is not None:  # what the shading uses (thesis 3.1.4)
            t = jaxfur.decode_tangent_map(gb.tangent_map, gb.tangent)
        tn = np.sum(np.asarray(t) * np.asarray(gb.normal), axis=0)[m]
        return sc, float(np.median(tn))

    flow, tn_flow = tilt('[mesh]\ntangent_map = "flow"\n[fur]\nlift = 0.5\n')
    combs, tn_combs = tilt('[mesh]\ntangent_map = "combs"\n[fur]\nlift = 0.5\n')
    assert flow.tangent_map is not None and combs.tangent_map is None
    assert abs(tn_flow) < 0.05  # the baked map lies in the skin's plane
    # lift 0.5 on an in-plane comb: T.N = 0.5 / sqrt(1 + 0.25) = 0.447 (the flow's combs lie
    # in the plane up to their interpolation across a triangle)
    assert tn_combs == pytest.approx(0.5 / np.sqrt(1.25), abs=0.03)
    _, tn0 = tilt('[mesh]\ntangent_map = "combs"\n[fur]\nlift = 0.0\n')
    assert abs(tn0) < 0.05
    # on a mesh file "combs" is what it gets without a map: its [fur] comb
    _obj(tmp_path)
    sc = load_scene(_scene(tmp_path, '[mesh]\npath = "tri.obj"\ntangent_map = "combs"\n'))
    assert sc.tangent_map is None
