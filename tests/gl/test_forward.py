"""The forward GL path (one shading pass over the mesh) against the G-buffer path and JAX.

Both GL paths rasterise the same triangles with the same vertex stage (``invariant
gl_Position``) at the same sample positions, and ``forward.frag`` computes each surface
quantity with ``gbuffer.frag``'s expression; the G-buffer targets are float32, so nothing is
rounded between the passes. So the comparison is over every sample, silhouette included
(nothing is excluded), and uncovered samples must be zero in both.
"""

import dataclasses

import numpy as np
import pytest
import trimesh
from conftest import small_default_scene

import jaxfur
from jaxfur import Light
from jaxfur.gl import ForwardRenderer, RealtimeRenderer, gl_context
from jaxfur.scene import Camera, Mesh

BOUND = 1e-4  # the contract: max abs difference of the two GL paths on covered samples
# Regression bound beside it: measured 0 (bit-identical on llvmpipe) over this file.
REGRESSION = 1e-6


def _both(scene, fu, **kw):
    """Samples of both paths, and the coverage of the G-buffer pass."""
    with ForwardRenderer(scene, **kw) as f, RealtimeRenderer(scene, **kw) as g:
        f.set_fu(fu)
        g.set_fu(fu)
        f.draw()
        g.draw()
        gb = g.gpass.read()
        return f.read_samples(), g.read_samples(), np.asarray(gb.mask), gb, f.read(), g.read()


def _check(a, b, mask):
    assert a.shape == b.shape and np.isfinite(a).all()
    assert mask.sum() > 0.1 * mask.size  # a real image, not an empty frame
    err = np.abs(a - b)[:, mask].max()
    assert err <= BOUND, f"{err:.3g} breaks the contract {BOUND:g}"
    assert err <= REGRESSION, f"{err:.3g}: within the contract, over the regression bound"
    assert np.all(a[:, ~mask] == 0) and np.all(b[:, ~mask] == 0)  # background untouched


@pytest.fixture(scope="module")
def dog():
    return small_default_scene(48, 36)


@pytest.mark.parametrize(
    ("fu", "drying", "ssaa"), [(0.0, False, 1), (0.6, True, 1), (1.0, False, 2)]
)
def test_default_dog_matches_the_gbuffer_path(dog, fu, drying, ssaa):
    """The built-in dog (albedo, wetness and tangent maps) wetting, drying and with SSAA."""
    a, b, mask, _, ra, rb = _both(dog, fu, drying=drying, ssaa=ssaa)
    _check(a, b, mask)
    assert np.abs(ra - rb).max() <= REGRESSION  # the resolved images too


def test_forward_path_matches_jax_on_the_gbuffer(dog):
    """Independently of the G-buffer shading pass: JAX shading the read-back G-buffer."""
    a, _, mask, gb, _, _ = _both(dog, 0.5)
    ref = np.asarray(jaxfur.shade(gb, dog.fur, dog.lights, fu=0.5), np.float64)
    err = np.abs(a - ref)[:, mask].max()
    assert err <= BOUND
    assert err <= 2e-6  # the parity file's regression bound (test_glsl_parity.py)


@pytest.fixture(scope="module")
def ball():
    """A coarse closed icosphere, plain colour, per-vertex wetness and drying maps."""
    s = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(s.vertices, np.float32)
    mesh = Mesh(
        v, v / np.linalg.norm(v, axis=1, keepdims=True), None, np.asarray(s.faces, np.uint32)
    ).with_comb((0.0, -1.0, 0.0))
    cam = Camera((0.0, 0.3, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 40, 40)
    rng = np.random.default_rng(3)
    return jaxfur.Scene(
        mesh=mesh, camera=cam, lights=(Light((0.3, 0.8, 0.6)), Light((-0.5, 0.2, 0.8))),
        fur=jaxfur.preset("tiger"), fu=0.4, albedo=np.asarray((0.5, 0.3, 0.1), np.float32),
        wetness_map=rng.uniform(0, 1, len(v)).astype(np.float32),
        drying_map=rng.uniform(0, 1, len(v)).astype(np.float32),
    )  # fmt: skip


@pytest.mark.parametrize("two_sided", [False, True])
def test_ball_with_per_vertex_maps_one_and_two_sided(ball, two_sided):
    a, b, mask, _, _, _ = _both(dataclasses.replace(ball, two_sided=two_sided), 0.4, drying=True)
    _check(a, b, mask)


def test_nearest_first_and_the_depth_prepass_give_the_same_image(dog):
    """The default (nearest-first order, no pre-pass), the depth pre-pass in the mesh's
    order (the path before) and neither: the depth test keeps the nearest fragment either
    way; from an orbited camera too (re-sorted for it)."""
    kinds = ({}, {"prepass": True, "order": False}, {"order": False})
    orbit = dataclasses.replace(dog.camera, eye=(-1.5, 1.2, 3.9))
    with ForwardRenderer(dog) as f, ForwardRenderer(dog, **kinds[1]) as g:
        with ForwardRenderer(dog, **kinds[2]) as h:
            for cam in (None, orbit):
                images = []
                for r in (f, g, h):
                    r.draw(cam)
                    images.append(r.read())
                assert f.nearest_first.key == (tuple(f.camera.eye), tuple(f.camera.target), False)
                for other in images[1:]:
                    assert np.abs(images[0] - other).max() <= REGRESSION
    assert f.nearest_first.key[0] == orbit.eye and g.nearest_first is None


# Host interpolation against each fragment's: the same float32 equation, but the shader may
# fuse its multiply-add, so a few float32 ulps are allowed; measured 0 (bit-identical).
HOIST_BOUND = 1e-6


def test_hoisted_parameters_match_the_per_fragment_path_and_jax(dog):
    """A WetDry without maps (one wetness for every pixel): interpolated once on the host
    (a FurParams program: no fu, no wet.* uniforms) against each fragment interpolating,
    and against JAX shading the G-buffer; set_fu after building takes the same path."""
    nomap = dataclasses.replace(dog, wetness_map=None, fu=0.9)
    fu = 0.35
    with ForwardRenderer(nomap) as f, ForwardRenderer(nomap, hoist=False) as g:
        with RealtimeRenderer(nomap) as rt:
            assert f.hoist and rt.hoist and not g.hoist
            assert "fu" not in f.prog and "wet.Ks" not in f.prog and "fu" in g.prog
            for r in (f, g, rt):
                r.set_fu(fu)
                r.draw()
            a, b, c = f.read_samples(), g.read_samples(), rt.read_samples()
            gb = rt.gpass.read()
    mask = np.asarray(gb.mask)
    assert mask.sum() > 0.1 * mask.size
    assert np.abs(a - b).max() <= HOIST_BOUND
    assert np.abs(a - c).max() <= REGRESSION  # both GL paths hoisted: the same values
    ref = np.asarray(jaxfur.shade(gb, nomap.fur, nomap.lights, fu=fu), np.float64)
    err = np.abs(a - ref)[:, mask].max()
    assert err <= BOUND
    assert err <= 2e-6  # the parity file's regression bound (test_glsl_parity.py)
    assert np.abs(a - np.asarray(jaxfur.shade(gb, nomap.fur, nomap.lights, fu=0.9))).max() > 1e-3


def test_takes_a_context_releases_and_refuses_another_size(dog):
    ctx = gl_context()
    with ForwardRenderer(dog, ctx=ctx) as f:
        assert f.ctx is ctx
        with pytest.raises(ValueError, match="image size"):
            f.draw(dataclasses.replace(dog.camera, width=10))
        owned = list(f._owned)
    assert owned and not f._owned  # all released on leaving the block
    f.release()  # twice is safe
    with pytest.raises(ValueError, match="ssaa"):
        ForwardRenderer(dog, ssaa=3)


class _Buffer:  # stands in for the GL index buffer
    def write(self, data):
        self.faces = np.frombuffer(data, np.uint32).reshape(-1, 3)


def test_nearest_first_sorts_runs_of_triangles_by_their_nearest_depth(monkeypatch):
    """Five one-triangle-wide strips at known depths from a camera looking down -z: runs of
    two (the last one short) go nearest first, each run in the mesh's order."""
    from jaxfur.gl import _drawing

    monkeypatch.setattr(_drawing, "NEAREST_FIRST_RUN", 2)
    z = np.array([-3.0, -4.0, -1.0, -2.0, -5.0], np.float32)  # triangle i in the plane z[i]
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    v = np.concatenate([tri + [0, 0, zi] for zi in z])
    faces = np.arange(15, dtype=np.uint32).reshape(5, 3)
    mesh = Mesh(v, np.tile([0.0, 0.0, 1.0], (15, 1)).astype(np.float32), None, faces)
    cam = Camera((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 8, 8)
    nf = _drawing.NearestFirst(mesh, _Buffer())
    nf.update(cam)
    # depths 1 - z = 4 5 2 3 6: runs (0, 1) at 4, (2, 3) at 2, (4,) at 6
    assert nf.ibo.faces.tolist() == faces[[2, 3, 0, 1, 4]].tolist()
    nf.update(dataclasses.replace(cam, eye=(0.0, 0.0, -9.0)))  # from behind, looking at +z
    # depths z + 9 = 6 5 8 7 4: runs at 5, 7, 4; inside a run the mesh's order (0 before 1)
    assert nf.ibo.faces.tolist() == faces[[4, 0, 1, 2, 3]].tolist()
    nf.ibo.faces = None
    nf.update(dataclasses.replace(cam, eye=(0.0, 0.0, -9.0)))  # the same camera: no rewrite
    assert nf.ibo.faces is None
    # culling: from z = -2.5 looking at +z the eye is in front of the planes z = -3, -4, -5
    # (counter-clockwise from there: front faces) and behind z = -1, -2 (left out); the
    # sort is as without culling (runs at -1.5, 0.5, -2.5 along +z: (4,), (0, 1), (2, 3))
    inside = Camera((0.2, 0.2, -2.5), (0.2, 0.2, 9.0), (0.0, 1.0, 0.0), 30.0, 8, 8)
    nf.update(inside, cull=True)
    assert nf.count == 3 and nf.ibo.faces.tolist() == faces[[1, 0, 4]][[2, 1, 0]].tolist()
    nf.update(inside)  # the key holds the choice: everything again
    assert nf.count == 5
    edge_on = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], np.float32)  # in the plane y = 0
    flat = Mesh(edge_on, np.tile([0.0, 1.0, 0.0], (3, 1)).astype(np.float32), None, faces[:1])
    nf = _drawing.NearestFirst(flat, _Buffer())
    nf.update(dataclasses.replace(cam, eye=(0.3, 0.0, 4.0)), cull=True)  # the eye in its plane
    assert nf.count == 1  # kept: GL's own culling decides edge-on triangles


def _box(flip=False, drop=0):
    b = trimesh.creation.box()
    faces = np.asarray(b.faces, np.uint32)[drop:]
    return Mesh(
        np.asarray(b.vertices, np.float32),
        np.asarray(b.vertex_normals, np.float32),
        None,
        np.ascontiguousarray(faces[:, ::-1] if flip else faces),
    )


def test_closed_outward_and_beyond_the_near_plane(dog):
    from jaxfur.gl._drawing import beyond_near_plane, closed_outward

    assert closed_outward(_box()) and closed_outward(dog.mesh)  # the dog: seams merged
    assert not closed_outward(_box(flip=True))  # wound inward
    assert not closed_outward(_box(drop=1))  # a hole
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 8, 8)
    assert beyond_near_plane(_box(), cam)
    assert not beyond_near_plane(_box(), dataclasses.replace(cam, near=3.7))  # cuts the box
    assert not beyond_near_plane(_box(), dataclasses.replace(cam, eye=(0.0, 0.0, 0.2)))


# Culling can only change samples where a back face won a depth tie with a front face at a
# silhouette: measured 0 and 1 (of 261 covered, by 6.2e-4) on the small dog from the two
# views here, <= 3 samples of 512^2 by <= 7.5e-4 over eight orbits of the full-size dog.
CULL_CHANGED = 0.01  # at most this share of the covered samples may differ


def test_culling_and_clearing_only_the_mesh_bands_keep_every_frame_right(dog):
    """Frames from a moving camera, culled on both paths (each frame clearing only the
    bands the mesh covers now or covered the frame before), against the forward path
    drawing every triangle and against a culled forward renderer clearing everything each
    frame; every covered sample lies in its camera's bands; a near plane that cuts the
    mesh turns both off."""
    from jaxfur.gl._drawing import CLEAR_BAND, BackFaceCulling, screen_bands

    cams = [None] + [dataclasses.replace(dog.camera, eye=(x, 1.2, 3.9)) for x in (-1.5, 2.5)]
    cams.append(dataclasses.replace(cams[-1], near=4.0))  # the near plane cuts the mesh
    with ForwardRenderer(dog) as f, ForwardRenderer(dog, cull=True) as g:
        rt = RealtimeRenderer(dog, cull=True, ctx=f.ctx)
        full = ForwardRenderer(dog, cull=True, ctx=f.ctx)
        full.clearing.update = lambda camera: None  # every frame clears everything
        assert g.cull and not f.cull and rt.gpass.culling.possible
        for cam in cams:
            for r in (f, g, rt, full):
                r.draw(cam)
            a, b = f.read(), g.read()
            assert np.array_equal(b, full.read())  # the clear regions
            assert np.abs(rt.read() - b).max() <= REGRESSION  # the culled paths' own bound
            covered = (a != 0).any(axis=0)
            changed = (a != b).any(axis=0)
            assert covered.sum() > 0.05 * covered.size
            assert changed.sum() <= CULL_CHANGED * covered.sum()
            assert changed.sum() <= 1 and np.abs(a - b).max() <= 1e-3  # regression: as measured
            bands = screen_bands(dog.mesh, g.camera, g.size)
            if g.camera.near == 4.0:
                assert bands is None and not g.culls and not rt.gpass.culling.on
                assert g.nearest_first.count == len(dog.mesh.faces)
                continue
            assert g.culls and g.nearest_first.count < 0.6 * len(dog.mesh.faces)
            assert rt.gpass.culling.on and rt.gpass.nearest_first.count == g.nearest_first.count
            rows, cols = np.nonzero(covered[::-1])  # rows from the bottom, as GL counts
            x0, x1 = bands[0][rows // CLEAR_BAND], bands[1][rows // CLEAR_BAND]
            assert np.all((x0 <= cols) & (cols < x1))
        rt.release()
        full.release()
    assert not BackFaceCulling(dog.mesh, True, True).possible  # two-sided: back faces seen


def test_clip_coordinates_are_the_float64_product():
    """``_drawing._clip_coordinates`` (column by column, no BLAS call) is ``(p, 1) @ VP.T``
    in float64 to rounding."""
    from jaxfur.gl._drawing import _clip_coordinates

    rng = np.random.default_rng(2)
    p = rng.normal(size=(300, 3)).astype(np.float32)
    mesh = Mesh(p, p / np.linalg.norm(p, axis=1, keepdims=True), None, np.zeros((0, 3), int))
    cam = Camera(eye=(0.5, 1.0, 4.0), target=(0.0, 0.2, 0.0))
    ph = np.column_stack([p.astype(np.float64), np.ones(len(p))])
    m = cam.view_proj()
    bound = 8 * np.finfo(np.float64).eps * (np.abs(ph) @ np.abs(m).T)
    assert (np.abs(_clip_coordinates(mesh, cam) - ph @ m.T) <= bound).all()
