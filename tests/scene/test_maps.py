"""Named per-vertex maps (height, rain, sun) on the built-in dog and on mesh files, the
wetting and drying order they give through ``local_wetness`` (SPEC 5.2 revision 2), and
cameras fitted to a mesh."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.model import local_wetness
from jaxfur.scene import Camera, Mesh, fit_camera, load_scene, vertex_map
from jaxfur.scene._builtin import builtin_mesh, dachshund, surface_samples
from jaxfur.scene._framing import clip_planes

FU = np.linspace(0.0, 1.0, 41)


@functools.cache
def dog_mesh():
    return builtin_mesh("dachshund")


@functools.cache
def landmarks():
    """Vertex indices of the top of the back (nearest the withers and the rump landmarks,
    and halfway between) and of the belly below them (the lowest torso vertices facing
    down at the same x, near the midline)."""
    d = dachshund()
    p, n = d.positions, d.normals
    lm = d.landmarks
    back = [int(np.argmin(np.linalg.norm(p - lm[k], axis=1))) for k in ("withers", "rump")]
    mid = (lm["withers"] + lm["rump"]) / 2
    top = (d.regions["torso"] > 0.5) & (n[:, 1] > 0.8) & (np.abs(p[:, 2]) < 0.05)
    back.append(int(np.flatnonzero(top)[np.argmin(np.abs(p[top, 0] - mid[0]))]))
    belly = []
    trunk = d.regions["torso"] + d.regions["chest"]
    under = (trunk > 0.5) & (n[:, 1] < -0.8) & (np.abs(p[:, 2]) < 0.05)
    for x in (lm["withers"][0] - 0.1, mid[0], lm["rump"][0] + 0.15):
        near = under & (np.abs(p[:, 0] - x) < 0.05)
        belly.append(int(np.flatnonzero(near)[np.argmin(p[near, 1])]))
    # sanity: the back is high on the body, the belly low
    assert p[back, 1].min() > 0.7 and p[belly, 1].max() < 0.45
    return np.array(back), np.array(belly)


def _local(fu, wet=None, dry=None, drying=False):
    """Local wetness at every vertex for each ``fu``: ``(len(fu), n)``."""
    w = None if wet is None else jnp.asarray(wet, jnp.float64)
    d = None if dry is None else jnp.asarray(dry, jnp.float64)
    return np.stack([np.asarray(local_wetness(jnp.float64(f), w, d, drying=drying)) for f in fu])


def test_rain_wets_the_top_of_the_back_before_the_belly():
    rain = vertex_map("rain", dog_mesh())
    back, belly = landmarks()
    loc = _local(FU, wet=rain)
    b, u = loc[:, back], loc[:, belly]
    assert (b.min(1) >= u.max(1) - 1e-12).all()  # never is the belly wetter than the back
    # partway through the rain, the back is soaking while the belly is still dry
    assert ((b.min(1) > 0.5) & (u.max(1) == 0)).any()
    assert loc[-1].min() == 1 and loc[0].max() == 0  # dry at fu 0, soaked at fu 1


@pytest.mark.parametrize("drying_map", ["sun", None])  # None: the inverted rain map
def test_drying_dries_the_top_of_the_back_before_the_belly(drying_map):
    mesh = dog_mesh()
    rain = vertex_map("rain", mesh)
    sun = None if drying_map is None else vertex_map("sun", mesh)
    back, belly = landmarks()
    fu = FU[::-1]  # drying: from soaked to dry
    loc = _local(fu, wet=rain, dry=sun, drying=True)
    b, u = loc[:, back], loc[:, belly]
    assert (b.max(1) <= u.min(1) + 1e-12).all()  # the back is never wetter than the belly
    assert ((b.max(1) == 0) & (u.min(1) > 0.5)).any()  # back dry, belly still wet
    assert loc[0].min() == 1 and loc[-1].max() == 0


def test_sun_drying_map_follows_the_sun():
    """A sun from the dog's right (+z) dries its right flank first (white in the map)."""
    mesh = dog_mesh()
    m = vertex_map("sun", mesh, sun=(0.0, 0.3, 1.0))
    right, left = mesh.normals[:, 2] > 0.8, mesh.normals[:, 2] < -0.8
    assert m[right].mean() > m[left].mean() + 0.4


def _sphere(n_lat=24, n_lon=48, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """A closed UV sphere without UVs (poles shared), y up."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    v = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]])
    faces = []
    for j in range(n_lon):
        k = (j + 1) % n_lon
        faces.append([0, 1 + k, 1 + j])
        last = 1 + (n_lat - 2) * n_lon
        faces.append([last + n_lon, last + j, last + k])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            k = (j + 1) % n_lon
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + k
            c, d = a + n_lon, b + n_lon
            faces += [[a, b, d], [a, d, c]]
    f = np.asarray(faces, np.uint32)
    return Mesh(
        (v * radius + np.asarray(centre)).astype(np.float32),
        v.astype(np.float32),
        None,
        f,
    )


def test_height_map_is_zero_at_the_top_and_one_at_the_bottom():
    s = _sphere(radius=3.0, centre=(5.0, 2.0, 0.0))
    m = vertex_map("height", s)
    y = s.positions[:, 1].astype(np.float64)
    np.testing.assert_allclose(m, (y.max() - y) / (y.max() - y.min()), atol=1e-6)


def test_rain_and_sun_maps_do_not_depend_on_the_mesh_scale():
    a, b = _sphere(), _sphere(radius=250.0, centre=(1e3, -40.0, 7.0))
    for name in ("rain", "sun"):
        diff = np.abs(vertex_map(name, a) - vertex_map(name, b))
        # equal up to rounding; a vertex on a shadow-map bin edge may flip its visibility
        assert (diff < 1e-5).mean() > 0.99 and diff.max() < 0.1
    rain = vertex_map("rain", a)
    up, down = a.normals[:, 1] > 0.9, a.normals[:, 1] < -0.9
    assert rain[up].max() < 0.25 and rain[down].min() > 0.75  # the top wets first


def test_surface_samples_fill_a_coarse_mesh():
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    pts = surface_samples(tri, np.array([[0, 1, 2]]), 0.05)
    assert len(pts) == 3 + int(np.ceil(0.5 / 0.05**2)) - 1
    assert (pts[:, 2] == 0).all() and (pts[:, :2] >= -1e-12).all()
    assert (pts[:, 0] + pts[:, 1] <= 1 + 1e-12).all()  # inside the triangle


def _project(cam: Camera, p):
    """Pixel coordinates (x right, y down) of points through ``view_proj``."""
    h = np.c_[p, np.ones(len(p))] @ cam.view_proj().T
    ndc = h[:, :3] / h[:, 3:]
    return (ndc[:, 0] + 1) / 2 * cam.width, (1 - ndc[:, 1]) / 2 * cam.height, ndc[:, 2], h[:, 3]


@pytest.mark.parametrize("size", [(64, 48), (40, 80)])
def test_fitted_camera_frames_the_mesh(size):
    w, h = size
    p = dachshund().positions.astype(np.float64) * 37.0 + np.array([100.0, -5.0, 3.0])
    cam = fit_camera(p, width=w, height=h, fov_y=35.0)
    x, y, z, depth = _project(cam, p)
    m = 0.06  # FIT_MARGIN
    assert (depth > 0).all() and (np.abs(z) < 1).all()  # in front, inside the clip planes
    lo_x, hi_x, lo_y, hi_y = x.min() / w, x.max() / w, y.min() / h, y.max() / h
    assert min(lo_x, lo_y) >= m - 1e-6 and max(hi_x, hi_y) <= 1 - m + 1e-6
    # tight on one axis and centred on both
    assert min(lo_x, lo_y) == pytest.approx(m, abs=2e-3)
    assert (lo_x + hi_x) / 2 == pytest.approx(0.5, abs=2e-3)
    assert (lo_y + hi_y) / 2 == pytest.approx(0.5, abs=2e-3)


def test_clip_planes_hold_the_mesh_at_any_scale():
    p = np.array([[0.0, 0, 0], [1000.0, 0, 0], [0, 500.0, 0]])
    cam = clip_planes(Camera((500.0, 250.0, 3000.0), (500.0, 250.0, 0.0)), p)
    z = _project(cam, p)[2]
    assert (np.abs(z) < 1).all()
    assert cam.far > 3000 and cam.near < 3000 - 560


def _write_sphere_obj(path, scale=1.0):
    s = _sphere(12, 24, radius=scale)
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in s.positions]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in s.faces]
    path.write_text("\n".join(lines) + "\n")


def test_mesh_file_without_uvs_or_camera_gets_rain_and_sun_maps_and_a_framed_view(tmp_path):
    _write_sphere_obj(tmp_path / "ball.obj", scale=400.0)  # far beyond the default far plane
    (tmp_path / "s.toml").write_text(
        '[mesh]\npath = "ball.obj"\nwetness_map = "rain"\ndrying_map = "sun"\n'
        "sun = [0.0, 1.0, 0.0]\n[camera]\nwidth = 40\nheight = 30\n"
    )
    sc = load_scene(tmp_path / "s.toml")
    n = len(sc.mesh.positions)
    assert sc.wetness_map.shape == (n,) and sc.drying_map.shape == (n,)
    gb = jaxfur.scene_gbuffer(sc)
    mask = np.asarray(gb.mask)
    assert mask.sum() > 0.3 * mask.size
    assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
    # the G-buffer carries the per-vertex maps: the top of the ball wets first (dark) and
    # dries first under a sun overhead (white)
    wet, dry = np.asarray(gb.wetness), np.asarray(gb.drying)
    rows = np.flatnonzero(mask.any(1))
    top, bottom = rows[0] + 1, rows[-1] - 1
    assert wet[top][mask[top]].mean() < wet[bottom][mask[bottom]].mean() - 0.3
    assert dry[top][mask[top]].mean() > dry[bottom][mask[bottom]].mean() + 0.3


def test_per_vertex_map_is_interpolated_across_each_triangle():
    """One triangle seen face-on with per-vertex wetness (0, 1, 0.5): the G-buffer value at
    each covered pixel is the barycentric interpolation at the pixel centre (by hand)."""
    from jaxfur.gl._raster import rasterize

    v = np.array([[-1.0, -1, 0], [1, -1, 0], [-1, 1, 0]], np.float32)
    mesh = Mesh(
        v, np.tile([[0, 0, 1.0]], (3, 1)).astype(np.float32), None, np.array([[0, 1, 2]], np.uint32)
    )
    cam = Camera((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0, 16, 16)
    vals = np.array([0.0, 1.0, 0.5], np.float32)
    gb = rasterize(mesh, cam, (0.3, 0.2, 0.1), wetness=vals, drying=1 - vals)
    d = cam.rays()
    t = -3.0 / d[2]
    X, Y = t * d[0], t * d[1]  # the pixel centres' points on z = 0
    # barycentrics of (X, Y) in the triangle (-1,-1), (1,-1), (-1,1)
    l1, l2 = (X + 1) / 2, (Y + 1) / 2
    expect = l1 * 1.0 + l2 * 0.5
    inside = (l1 > 0.02) & (l2 > 0.02) & (l1 + l2 < 0.98)
    m = np.asarray(gb.mask)
    assert m[inside].all() and inside.sum() > 30
    np.testing.assert_allclose(np.asarray(gb.wetness)[inside], expect[inside], atol=2e-6)
    np.testing.assert_allclose(np.asarray(gb.drying)[inside], 1 - expect[inside], atol=2e-6)
    with pytest.raises(ValueError, match="per-vertex wetness map of 2 values"):
        rasterize(mesh, cam, (0.3, 0.2, 0.1), wetness=vals[:2])


def test_dot_is_the_float64_product():
    """``_maps._dot`` (three products, two sums: no BLAS call) is ``a @ v`` in float64 to
    rounding, for float32 and float64 points; against ``UP`` it is the y component."""
    from jaxfur.scene import _maps

    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 3))
    v = rng.normal(size=3)
    for x in (a, a.astype(np.float32)):
        want = np.asarray(x, np.float64) @ v
        got = _maps._dot(x, v)
        assert got.dtype == np.float64
        bound = 4 * np.finfo(np.float64).eps * (np.abs(x) @ np.abs(v))
        assert (np.abs(got - want) <= bound).all()
    np.testing.assert_array_equal(_maps._dot(a, _maps.UP), a[:, 1])
