"""Cast shadows in GL (gl/_shadow.py, shaders/shadow.glsl; docs/model.md "Cast shadows").

The scene: a ground square (y = 0) with a unit box standing on it, lit from the side, seen
from above. Expected values come from an independent method, the box's shadow worked out
by hand (a rectangle on the ground for each light, a ray-slab test), and from the JAX twin
of the lookup (``model._cast_shadow``) on the atlas GL rendered. Then the shading: the
realtime (deferred) and forward renderers and ``shade_gl`` against JAX with the plane.
"""

import dataclasses

import numpy as np
import pytest

import jaxfur
from jaxfur.gl._forward import ForwardRenderer
from jaxfur.gl._raster import GBufferPass
from jaxfur.gl._realtime import RealtimeRenderer
from jaxfur.gl._shade import shade_gl
from jaxfur.model import Light, _cast_shadow
from jaxfur.render._render import parity
from jaxfur.scene import SceneError, load_scene
from jaxfur.scene._camera import Camera
from jaxfur.scene._file import Scene
from jaxfur.scene._mesh import Mesh

# the box's shadow on the ground, by hand: the unit box [-1/2, 1/2] x [0, 1] x [-1/2, 1/2]
# shadows the ground point (x, 0, z) when the ray toward L crosses it: for L = (0.6, 0.8,
# 0), x in [-1/2 - 0.6/0.8, 1/2] and z in [-1/2, 1/2]; for L = (0, 0.7, 0.7), x in
# [-1/2, 1/2] and z in [-1/2 - 1, 1/2]
LIGHTS = (Light((0.6, 0.8, 0.0)), Light((0.0, 0.7, 0.7), (0.5, 0.5, 0.6)))
SHADOWS = (((-1.25, 0.5), (-0.5, 0.5)), ((-0.5, 0.5), (-1.5, 0.5)))  # (x range, z range)
# Promise: the GL plane equals the JAX twin's lookup to 2e-2 where the positions differ by
# the rasteriser's interpolation; measured 0 on this scene (regression bound 1e-3).
TWIN_PROMISE, TWIN_REGRESSION = 2e-2, 1e-3


def _quad(P, N, F, corner, u, v, n):
    b = len(P)
    for a, c in ((0, 0), (1, 0), (1, 1), (0, 1)):
        P.append(np.add(corner, np.multiply(a, u) + np.multiply(c, v)))
        N.append(n)
    F.extend([(b, b + 1, b + 2), (b, b + 2, b + 3)])


@pytest.fixture(scope="module")
def ground_and_box() -> Mesh:
    P, N, F = [], [], []
    _quad(P, N, F, (-2, 0, 2), (4, 0, 0), (0, 0, -4), (0, 1, 0))  # ground
    _quad(P, N, F, (-0.5, 1, 0.5), (1, 0, 0), (0, 0, -1), (0, 1, 0))  # top
    _quad(P, N, F, (0.5, 0, 0.5), (0, 0, -1), (0, 1, 0), (1, 0, 0))  # +x
    _quad(P, N, F, (-0.5, 0, -0.5), (0, 0, 1), (0, 1, 0), (-1, 0, 0))  # -x
    _quad(P, N, F, (-0.5, 0, 0.5), (1, 0, 0), (0, 1, 0), (0, 0, 1))  # +z
    _quad(P, N, F, (0.5, 0, -0.5), (-1, 0, 0), (0, 1, 0), (0, 0, -1))  # -z
    P, N = np.asarray(P, np.float32), np.asarray(N, np.float32)
    combs = np.tile(np.float32([1, 0, 0]), (len(P), 1))
    return Mesh(P, N, np.zeros((len(P), 2), np.float32), np.asarray(F, np.uint32), combs)


TOP = Camera(
    eye=(0.0, 6.0, 0.01),
    target=(0.0, 0.0, 0.0),
    up=(0.0, 0.0, -1.0),
    fov_y=40.0,
    width=64,
    height=64,
)


def _ground_points(camera):
    """World points of the pixel centres on the plane y = 0, ``(3, h, w)`` float64."""
    d = camera.rays()
    t = -camera.eye[1] / d[1]
    return np.asarray(camera.eye)[:, None, None] + t * d


@pytest.fixture(scope="module")
def top_view(ground_and_box):
    with GBufferPass(
        ground_and_box, TOP, (0.5, 0.4, 0.3), two_sided=True, shadow_lights=LIGHTS
    ) as gp:
        gp.draw()
        gb = gp.read()
        atlas = gp.atlas
        return gb, atlas.read(), atlas.view_proj, atlas.directions, atlas.offset


def test_the_shadows_are_where_the_hand_computation_puts_them(top_view):
    gb, *_ = top_view
    P = _ground_points(TOP)
    ground = np.asarray(gb.mask) & ((np.abs(P[0]) > 0.65) | (np.abs(P[2]) > 0.65))
    # a band around each edge is the filter's: 2 texels of the slot (radius 2.9 x 1.01)
    texel = 2 * np.sqrt(2 * 2.0**2 + 0.5**2) * 1.01 / _cast_shadow.SHADOW_MAP_SIZE
    band = 2.5 * texel
    vis = np.asarray(gb.visibility)
    assert vis.shape == (2, 64, 64)
    for i, ((x0, x1), (z0, z1)) in enumerate(SHADOWS):
        inside = (P[0] > x0) & (P[0] < x1) & (P[2] > z0) & (P[2] < z1)
        dist = np.minimum.reduce([np.abs(P[0] - x0), np.abs(P[0] - x1)])
        dist = np.where((P[2] > z0 - band) & (P[2] < z1 + band), dist, np.inf)  # near an x edge
        dz = np.minimum(np.abs(P[2] - z0), np.abs(P[2] - z1))
        dz = np.where((P[0] > x0 - band) & (P[0] < x1 + band), dz, np.inf)
        clear = ground & (np.minimum(dist, dz) > band)
        assert (inside & clear).sum() > 40 and (~inside & clear).sum() > 1000
        np.testing.assert_array_equal(vis[i][clear & inside], 0.0)
        np.testing.assert_array_equal(vis[i][clear & ~inside], 1.0)


def test_the_plane_is_the_jax_twins_lookup(top_view):
    gb, atlas, view_proj, L, offset = top_view
    P = _ground_points(TOP).astype(np.float32)
    N = np.broadcast_to(np.float32([0, 1, 0])[:, None, None], P.shape)
    ground = np.asarray(gb.mask) & ((np.abs(P[0]) > 0.65) | (np.abs(P[2]) > 0.65))
    vis = np.asarray(gb.visibility)
    for i in range(2):
        want = np.asarray(
            _cast_shadow.cast_shadow(
                P,
                N,
                i,
                atlas=atlas,
                view_proj=view_proj.astype(np.float32),
                L=L.astype(np.float32),
                offset=np.float32(offset),
            )
        )
        err = np.abs(want - vis[i])[ground].max()
        assert err <= TWIN_PROMISE, f"light {i}: {err:.3g} over the promise"
        assert err <= TWIN_REGRESSION, f"light {i}: {err:.3g} over the regression bound"


def test_faces_turned_away_are_left_to_the_surface_shadow(ground_and_box):
    """Lit from -x, the box's +x face (N.L = -0.6) is behind the box itself: a depth test
    alone would shadow it; the facing ramp leaves it at 1 (f_surface's part, 3.6)."""
    cam = Camera(eye=(4.0, 1.5, 0.0), target=(0.0, 0.5, 0.0), fov_y=30.0, width=32, height=32)
    with GBufferPass(
        ground_and_box,
        cam,
        (0.5, 0.4, 0.3),
        two_sided=True,
        shadow_lights=(Light((-0.6, 0.8, 0.0)),),
    ) as gp:
        gp.draw()
        gb = gp.read()
    face = np.asarray(gb.mask) & (np.asarray(gb.normal)[0] > 0.99)
    assert face.sum() > 100
    np.testing.assert_array_equal(np.asarray(gb.visibility)[0][face], 1.0)


@pytest.fixture(scope="module")
def box_scene(ground_and_box):
    cam = Camera(eye=(2.0, 4.0, 3.0), target=(0.0, 0.3, 0.0), fov_y=40.0, width=48, height=36)
    return Scene(
        ground_and_box,
        cam,
        LIGHTS,
        jaxfur.preset("tiger"),
        fu=0.3,
        albedo=np.float32([0.5, 0.4, 0.3]),
        two_sided=True,
        cast_shadows=True,
    )


def test_renderers_shade_the_plane_as_jax_does(box_scene):
    """Deferred (the realtime renderer) against JAX on its G-buffer; the forward renderer
    and shade_gl (the G-buffer as textures) against the deferred samples."""
    p = parity(box_scene)
    assert p["max_abs_error"] <= 1e-4 and p["frac_over_1e-4"] == 0.0
    with RealtimeRenderer(box_scene) as rr:
        rr.draw()
        deferred = rr.read_samples()
        gb = rr.gpass.read()
    assert gb.visibility is not None and (np.asarray(gb.visibility) < 0.5).any()
    with ForwardRenderer(box_scene) as fr:
        fr.draw()
        forward = fr.read_samples()
    m = np.asarray(gb.mask)
    assert np.abs(forward - deferred)[:, m].max() <= 1e-5
    g = shade_gl(gb, box_scene.fur, box_scene.lights, fu=box_scene.fu)
    assert np.abs(g - deferred)[:, m].max() <= 1e-5
    # and the shadows darken: fewer lit pixels than the same scene without them
    with RealtimeRenderer(dataclasses.replace(box_scene, cast_shadows=False)) as rr:
        rr.draw()
        plain = rr.read_samples()
    assert (plain - deferred)[:, m].min() >= -1e-6 and (plain - deferred)[:, m].max() > 0.01


def test_scene_key_and_its_limits(tmp_path):
    path = tmp_path / "s.toml"
    lights = "".join(f"[[lights]]\ndirection = [0.1, 1.0, {k}.0]\n" for k in range(5))
    path.write_text(f"[mesh]\ncast_shadows = true\n{lights}")
    with pytest.raises(SceneError, match="cast_shadows = true with 5 lights.*at most 4"):
        load_scene(str(path))
    path.write_text('[mesh]\ncast_shadows = "yes"\n')
    with pytest.raises(ValueError, match=r"cast_shadows = \"yes\": expected true or false"):
        load_scene(str(path))
    path.write_text("[mesh]\ncast_shadows = true\n")
    assert load_scene(str(path), bake=False).cast_shadows


def test_no_lights_nothing_to_shadow(box_scene):
    """Cast shadows with no lights: no shadow maps (no zero-length arrays in the shaders),
    black in every path."""
    sc = dataclasses.replace(box_scene, lights=())
    with RealtimeRenderer(sc) as rr:
        rr.draw()
        assert rr.gpass.read().visibility is None and not rr.read_samples().any()
    with ForwardRenderer(sc) as fr:
        fr.draw()
        assert not fr.read_samples().any()
