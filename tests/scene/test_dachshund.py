"""The built-in dachshund (package data), its atlas rasteriser, hair flow and fur maps."""

import functools
import importlib.resources

import numpy as np
import pytest
import trimesh

from jaxfur.scene import _dachshund, _flow, _maps


@functools.cache
def dog():
    return _dachshund.load_dachshund()


@functools.cache
def raster(size=512):
    d = dog()
    return _dachshund.atlas_raster(d.uvs, d.faces, size)


def welded():
    """The watertight mesh: one vertex per ``weld`` id."""
    d = dog()
    v = np.zeros((d.weld.max() + 1, 3), np.float32)
    v[d.weld] = d.positions
    return v, d.weld[d.faces]


def test_arrays_shapes_dtypes_and_file_size():
    d = dog()
    n, m = len(d.positions), len(d.faces)
    assert d.positions.shape == d.normals.shape == d.flow.shape == d.comb.shape == (n, 3)
    assert d.uvs.shape == (n, 2) and d.faces.shape == (m, 3) and d.faces.dtype == np.uint32
    assert d.positions.dtype == d.normals.dtype == d.uvs.dtype == np.float32
    assert m >= 20_000
    assert sorted(d.regions) == sorted(_maps.REGIONS)
    np.testing.assert_allclose(sum(d.regions.values()), 1, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(d.normals, axis=1), 1, atol=1e-5)
    # vertices split at UV seams are copies of one welded vertex
    first = np.full(d.weld.max() + 1, -1)
    first[d.weld[::-1]] = np.arange(n)[::-1]
    np.testing.assert_array_equal(d.positions, d.positions[first[d.weld]])
    path = importlib.resources.files("jaxfur.scene").joinpath(_dachshund.DATA_FILE)
    assert path.stat().st_size <= 3_000_000


def test_mesh_is_one_closed_genus_zero_manifold():
    v, f = welded()
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.euler_number == 2  # genus 0
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.volume > 0  # outward-facing
    # the shape: long and low, paws on the ground, head toward +x
    lo, hi = v.min(0), v.max(0)
    assert abs(lo[1]) < 0.01 and hi[0] - lo[0] > 2 * (hi[1] - lo[1])


def _winding_along(v, f, axis, step=0.01):
    """Winding number along a grid of rays parallel to ``axis``: (max, final per ray)."""
    u, w = [a for a in range(3) if a != axis]
    lo = v.min(0)
    px = np.stack([(v[:, u] - lo[u]) / step + 0.371, (v[:, w] - lo[w]) / step + 0.613], -1)
    shape = (int(px[:, 1].max()) + 2, int(px[:, 0].max()) + 2)
    pixel, face, bary = _dachshund.rasterize_triangles(px[f], shape)
    depth = (v[f[face], axis] * bary).sum(1)
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    step_in = -np.sign(nrm[face, axis])  # +1 entering (normal against the ray), -1 leaving
    order = np.lexsort((depth, pixel))
    pixel, step_in = pixel[order], step_in[order]
    run = np.cumsum(step_in)
    start = np.r_[True, pixel[1:] != pixel[:-1]]
    group = np.cumsum(start) - 1
    run = run - (run - step_in)[start][group]  # winding number after each crossing, per ray
    end = np.r_[pixel[1:] != pixel[:-1], True]
    return run.max(), run.min(), run[end]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_no_self_overlap_along_rays(axis):
    """A cheap proxy for self-intersection: along a dense grid of rays (0.01 apart) the
    crossings alternate in and out, so no region is inside two sheets (the generator runs
    an exact triangle-triangle test with the same answer)."""
    v, f = welded()
    top, bottom, final = _winding_along(v.astype(np.float64), f.astype(np.int64), axis)
    assert top == 1 and bottom == 0 and (final == 0).all()


def test_uvs_in_unit_square_and_every_face_has_uv_area():
    d = dog()
    assert d.uvs.min() >= 0 and d.uvs.max() <= 1
    t = d.uvs[d.faces.astype(np.int64)].astype(np.float64)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    area = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) / 2
    assert (area > 0).all()


def test_atlas_points_cover_every_face_and_bilinear_lookups_stay_on_the_surface():
    d = dog()
    size = 512
    pts, valid = _dachshund.atlas_points(d.uvs, d.faces, d.positions, size)
    assert pts.shape == (size, size, 3) and valid.shape == (size, size)
    f = d.faces.astype(np.int64)
    uv, p = d.uvs.astype(np.float64), d.positions.astype(np.float64)
    # corners, edge midpoints and centroid of every UV triangle, bilinearly looked up
    bc = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]])
    bc = np.r_[bc, [[1 / 3, 1 / 3, 1 / 3]]]
    uvs = np.einsum("kc,mcd->mkd", bc, uv[f])
    want = np.einsum("kc,mcd->mkd", bc, p[f])
    x, y = uvs[..., 0] * size - 0.5, (1 - uvs[..., 1]) * size - 0.5
    j0, i0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - j0, y - i0
    got, ok = 0.0, True
    for di, dj, wgt in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)), (1, 0, (1 - fx) * fy)):
        ii, jj = np.clip(i0 + di, 0, size - 1), np.clip(j0 + dj, 0, size - 1)
        got, ok = got + pts[ii, jj] * wgt[..., None], ok & valid[ii, jj]
    ii, jj = np.clip(i0 + 1, 0, size - 1), np.clip(j0 + 1, 0, size - 1)
    got, ok = got + pts[ii, jj] * (fx * fy)[..., None], ok & valid[ii, jj]
    assert ok.all()  # no lookup reaches the background, chart borders included
    # a texel spans ~0.005 of the surface; seams stay within a couple of texels
    assert np.linalg.norm(got - want, axis=-1).max() < 0.02
    # the raster: a texel inside a UV triangle maps into that triangle
    r = raster()
    assert (r.face[r.covered] >= 0).all() and (r.bary[r.valid] >= 0).all()
    np.testing.assert_allclose(r.bary[r.valid].sum(-1), 1, atol=1e-5)


def test_atlas_points_of_a_single_triangle():
    uv = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]])
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    faces = np.array([[0, 1, 2]])
    pts, valid = _dachshund.atlas_points(uv, faces, pos, 64)
    covered = _dachshund.atlas_raster(uv, faces, 64).covered
    assert 0.3 * 64 * 64 < covered.sum() < 0.34 * 64 * 64  # the UV area is 0.32
    assert valid.sum() > covered.sum() + 3 * 3 * 0.8 * 64  # dilated past the edges
    np.testing.assert_allclose(pts[valid].sum(-1), np.minimum(pts[valid].sum(-1), 1), atol=1e-6)
    # v up: texel row 0 is v = 1, so the corner at v = 0.9 (y = 1) is near the top
    row, col = np.unravel_index(np.argmax(np.where(valid, pts[..., 1], -1)), valid.shape)
    assert row < 10 and col < 10
    assert not valid[32, 60] and valid[63 - 7, 7]


def test_shipped_flow_and_recomputed_flow_are_unit_tangents():
    d = dog()
    again = _flow.hair_flow(d.positions, d.normals, d.body)
    for t in (d.flow, again):
        assert t.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-5)
        assert np.abs((t * d.normals).sum(1)).max() <= 1e-5
    # the shipped flow is what hair_flow gives for the shipped body coordinates
    np.testing.assert_allclose(d.flow, again, atol=1e-5)


def test_flow_combs_head_to_tail_and_down_the_legs_and_ears():
    d = dog()
    t, r, n = d.flow, d.regions, d.normals
    back = (r["torso"] > 0.9) & (n[:, 1] > 0.8)
    legs = (r["leg"] > 0.9) & (np.abs(n[:, 1]) < 0.3)
    ears = (r["ear"] > 0.9) & (np.abs(n[:, 1]) < 0.3)
    tail = r["tail"] > 0.9
    assert t[back, 0].mean() < -0.8  # toward the tail
    assert t[legs, 1].mean() < -0.8 and t[ears, 1].mean() < -0.8  # downward
    assert t[tail, 0].mean() < -0.7
    # the chest whorl turns the flow around its centre
    c = d.landmarks["chest_whorl"]
    near = np.linalg.norm(d.positions - c, axis=1) < 0.05
    radial = d.positions[near] - c
    radial -= (radial * n[near]).sum(1, keepdims=True) * n[near]
    swirl = np.cross(n[near], radial / np.linalg.norm(radial, axis=1, keepdims=True))
    assert (t[near] * swirl).sum(1).mean() > 0.5


def test_fallback_flow_for_a_mesh_without_body_knowledge():
    m = trimesh.creation.capsule(height=2.0, radius=0.3, count=[16, 16])
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    t = _flow.hair_flow(np.asarray(m.vertices), np.asarray(m.vertex_normals), noise=0.0)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-5)
    assert np.abs((t * m.vertex_normals).sum(1)).max() <= 1e-5
    side = (np.abs(m.vertex_normals[:, 1]) < 0.2) & (np.abs(m.vertex_normals[:, 0]) < 0.5)
    assert (t[side, 0] < 0).all() and t[side, 1].mean() < -0.2  # along -x and down


def test_tangent_map_encodes_unit_tangents():
    d = dog()
    r = _dachshund.atlas_raster(d.uvs, d.faces, 128)
    rgb = _flow.bake_tangent_map(d.flow, d.normals, d.faces, r)
    assert rgb.shape == (128, 128, 3) and rgb.min() >= 0 and rgb.max() <= 1
    t = 2 * rgb - 1
    np.testing.assert_allclose(np.linalg.norm(t[r.valid], axis=-1), 1, atol=1e-5)
    np.testing.assert_allclose(t[~r.valid], 0, atol=1e-6)  # mid-grey: mesh tangent there
    nrm = _dachshund.bake(d.normals, d.faces, r)[r.valid]
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    assert np.abs((t[r.valid] * nrm).sum(-1)).max() < 1e-5


def _back_and_belly():
    d = dog()
    trunk = d.regions["torso"] + d.regions["chest"] > 0.9
    back = trunk & (d.normals[:, 1] > 0.85)
    belly = trunk & (d.normals[:, 1] < -0.85)
    assert back.sum() > 100 and belly.sum() > 100
    return back, belly


def test_rain_map_wets_the_back_before_the_belly():
    d = dog()
    m = _maps.rain_wetness(d.positions, d.normals, occluders=d.positions)
    assert m.dtype == np.float32 and m.min() >= 0 and m.max() <= 1
    back, belly = _back_and_belly()
    assert m[back].mean() < 0.2 and m[belly].mean() > 0.8  # dark wets first


def test_sun_map_dries_the_sunlit_back_first():
    d = dog()
    m = _maps.sun_drying(d.positions, d.normals, sun=(0.0, 1.0, 0.0), occluders=d.positions)
    assert m.min() >= 0 and m.max() <= 1
    back, belly = _back_and_belly()
    assert m[back].mean() > 0.7 and m[belly].mean() < 0.2  # white dries first (SPEC 5.2 rev. 2)
    # a sun from the dog's right (+z) dries its right flank before its left
    side = _maps.sun_drying(d.positions, d.normals, sun=(0.0, 0.3, 1.0), occluders=d.positions)
    right, left = d.normals[:, 2] > 0.8, d.normals[:, 2] < -0.8
    assert side[right].mean() > side[left].mean() + 0.4


def test_sky_visibility_is_lower_under_the_body():
    d = dog()
    sky = _maps.sky_visibility(d.positions, d.normals)
    back, belly = _back_and_belly()
    assert sky[back].mean() > 0.9 and sky[belly].mean() < 0.05


def _lum(c):
    return c @ np.array([0.2126, 0.7152, 0.0722])


@functools.cache
def albedo(breed):
    d = dog()
    return _maps.breed_albedo(breed, d.positions, d.normals, d.body)


@pytest.mark.parametrize("breed", _maps.BREEDS)
def test_breed_albedo_is_linear_rgb_in_range(breed):
    a = albedo(breed)
    assert a.shape == dog().positions.shape and a.dtype == np.float32
    assert np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1
    # per texel too, without body knowledge (a user mesh)
    pts, valid = _dachshund.atlas_points(dog().uvs, dog().faces, dog().positions, 32)
    b = _maps.breed_albedo(breed, pts, np.broadcast_to([0.0, 1.0, 0.0], pts.shape))
    assert b.shape == (32, 32, 3) and b.min() >= 0 and b.max() <= 1


def test_brown_dachshund_is_brown_with_a_darker_back():
    a = albedo("brown_dachshund")
    med = np.median(a, 0)
    assert 0.15 <= med[0] <= 0.35 and med[0] > med[1] > med[2]
    back, belly = _back_and_belly()
    assert _lum(a[back]).mean() < 0.9 * _lum(a[belly]).mean()


def test_black_and_tan_points():
    d, a = dog(), albedo("black_dachshund")
    assert np.median(_lum(a)) < 0.04  # black overall
    tan = lambda sel: np.median(a[sel, 0]) > 0.15 and np.median(a[sel, 0]) > np.median(a[sel, 2])
    muzzle = (d.regions["muzzle"] > 0.9) & (d.normals[:, 1] < 0.3)
    lower_legs = (d.regions["leg"] + d.regions["paw"] > 0.9) & (d.positions[:, 1] < 0.1)
    brows = np.linalg.norm(d.positions - d.landmarks["brow_l"], axis=1) < 0.02
    chest = np.linalg.norm(d.positions - d.landmarks["chest"], axis=1) < 0.04
    assert tan(muzzle) and tan(lower_legs) and tan(brows) and tan(chest)
    back, _ = _back_and_belly()
    assert _lum(a[back]).max() < 0.05


def test_dalmatian_has_black_spots_on_white():
    a = _lum(albedo("dalmatian"))
    black, white = (a < 0.05).mean(), (a > 0.6).mean()
    assert 0.05 < black < 0.45 and white > 0.45


def test_basset_tricolour():
    d, a = dog(), albedo("basset")
    back, belly = _back_and_belly()
    saddle = back & (np.abs(d.positions[:, 0]) < 0.3)
    lower_legs = (d.regions["leg"] > 0.9) & (d.positions[:, 1] < 0.15)
    head = (d.regions["head"] > 0.9) & (np.abs(d.positions[:, 2]) > 0.06)
    tail_tip = (d.regions["tail"] > 0.9) & (d.along > 0.9)
    assert np.median(_lum(a[saddle])) < 0.05
    for white in (lower_legs, belly, d.regions["muzzle"] > 0.9, tail_tip):
        assert np.median(_lum(a[white])) > 0.6
    r, g, b = np.median(a[head], 0)
    assert 0.2 < r < 0.5 and r > 1.5 * g > 2 * b  # tan
    ears = np.median(a[d.regions["ear"] > 0.9], 0)
    assert ears[0] > 0.2 and ears[0] > 1.5 * ears[1]


def test_tiger_stripes_wrap_around_the_body():
    d, a = dog(), albedo("tiger")
    lum = _lum(a)
    torso = d.regions["torso"] > 0.9
    flank = torso & (np.abs(d.normals[:, 2]) > 0.8)
    assert 0.1 < (lum[flank] < 0.05).mean() < 0.5
    # bands across the spine: along the top of the back and along each flank, dark and
    # orange alternate many times from shoulder to rump
    for line in (
        torso & (np.abs(d.positions[:, 2]) < 0.02) & (d.normals[:, 1] > 0.9),
        torso & (d.normals[:, 2] > 0.9),
        torso & (d.normals[:, 2] < -0.9),
    ):
        order = np.argsort(d.positions[line, 0])
        dark = lum[line][order] < 0.05
        assert np.count_nonzero(dark[1:] != dark[:-1]) >= 12
    _, belly = _back_and_belly()
    assert np.median(lum[belly]) > 0.5


def test_clump_variation_is_a_few_percent():
    p = np.random.default_rng(0).uniform(-1, 1, (20_000, 3))
    c = _maps.clump_variation(p)
    assert 0.005 < c.std() < 0.03 and 0.95 < c.min() and c.max() < 1.05
    # it varies at the scale of a few texels: neighbours 0.002 apart nearly agree
    near = _maps.clump_variation(p + 0.0005)
    assert np.abs(near - c).mean() < 0.3 * np.abs(c[1:] - c[:-1]).mean()
