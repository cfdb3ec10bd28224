"""The strand-reference generator's pure-Python parts (benchmarks/references/).

Root placement against the Poisson process it claims, the B-spline strands against their
hand-computed end points, the NumPy tangent twin against jaxfur's ``comb_tangent``, and the
exported scene file read back by ``jaxfur.load_scene`` (camera checked against the sphere's
analytic projection). The Mitsuba alignment check runs only with ``--extensive`` and an
installed ``mitsuba``.
"""

import math
import os
import sys
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "benchmarks", "references"))

import ref_scenes as sc  # noqa: E402
import ref_strands as st  # noqa: E402

# a unit square (area 1) as two triangles, and two triangles of areas 1 and 3
SQUARE = (
    np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
    np.array([[0, 1, 2], [0, 2, 3]]),
)
UNEVEN = (
    np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [3, 0, 0], [0, 6, 0]], float),
    np.array([[0, 1, 2], [0, 3, 4]]),
)  # areas 1 and 9: the second contains the first


def test_root_count_and_positions_follow_a_uniform_poisson_process():
    p, f = SQUARE
    rng = np.random.default_rng(3)
    D = 20_000.0
    tri, bary = st.sample_roots(p, f, D, rng)
    n = len(tri)
    assert abs(n - D) < 5 * math.sqrt(D)  # Poisson(area D), area 1
    assert np.all(bary >= 0) and np.allclose(bary.sum(1), 1)
    x = st.interpolate(p, f, tri, bary)
    # uniform on the square: each coordinate has mean 1/2, variance 1/12
    for k in (0, 1):
        assert abs(x[:, k].mean() - 0.5) < 5 * math.sqrt(1 / 12 / n)
    left = (x[:, 0] < 0.25).mean()  # a quarter of the area
    assert abs(left - 0.25) < 5 * math.sqrt(0.25 * 0.75 / n)


def test_roots_pick_triangles_by_area():
    p, f = UNEVEN
    tri, _ = st.sample_roots(p, f, 4000.0, np.random.default_rng(5))
    share = (tri == 0).mean()  # area 1 of 1 + 9
    assert abs(share - 0.1) < 5 * math.sqrt(0.1 * 0.9 / len(tri))


def test_comb_tangent_twin_matches_jaxfur_and_hand_values():
    rng = np.random.default_rng(0)
    N = rng.normal(size=(200, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    comb = np.array([0.0, -1.0, 0.0])
    ours = st.comb_tangent(N, comb, 0.15)
    theirs = np.asarray(jaxfur.comb_tangent(jnp.asarray(N.T), jnp.asarray(comb), 0.15)).T
    assert np.abs(ours - theirs).max() < 1e-12
    T = st.comb_tangent([[0, 0, 1.0]], [1.0, 0, 0], 0.15)
    assert np.allclose(T, np.array([[1, 0, 0.15]]) / math.sqrt(1 + 0.15**2))
    assert np.allclose(st.comb_tangent([[0, 1.0, 0]], [0, -1.0, 0], 0.15), [[0, 1, 0]])


def test_strands_start_at_the_root_along_T_and_end_at_the_tip_tapered():
    roots = np.array([[0.0, 0, 0], [1.0, 2, 3]])
    T = np.array([[1.0, 0, 0], [0, 0.6, 0.8]])
    pts, radii = st.grow(roots, T, 2.4, 0.30, 0.15)
    assert np.allclose(st.bspline(pts, 0.0), roots)
    assert np.allclose(st.bspline(pts, 1.0), roots + 2.4 * T)
    assert np.allclose(st.bspline(radii[..., None], 0.0)[:, 0], 0.30)
    assert np.allclose(st.bspline(radii[..., None], 1.0)[:, 0], 0.15)
    assert np.allclose(st.bspline(radii[..., None], 0.5)[:, 0], 0.225)
    d = st.bspline(pts, 1e-6) - st.bspline(pts, 0.0)
    assert np.allclose(d / np.linalg.norm(d, axis=1, keepdims=True), T, atol=1e-6)
    with pytest.raises(ValueError, match="rt"):
        st.grow(roots, T, 2.4, 0.30, 0.05)


def test_clumping_gathers_tips_keeps_roots_and_length():
    rng = np.random.default_rng(1)
    n = 4000
    roots = np.c_[rng.random((n, 2)) * 20, np.zeros(n)]  # a 20 x 20 patch
    T = np.tile([1.0, 0, 0.15], (n, 1)) / math.sqrt(1.0225)
    dry, _ = st.grow(roots, T, 2.4, 0.3, 0.15)
    wet, _ = st.grow(roots, T, 2.4, 0.3, 0.15, clump=0.8, rng=np.random.default_rng(2))
    assert np.allclose(wet[:, 1], roots) and np.allclose(wet[:, 2], dry[:, 2])
    seg = np.linalg.norm(np.diff(wet[:, 1:4], axis=1), axis=2)
    assert np.allclose(seg, 1.2)  # control polygon length l

    from scipy.spatial import cKDTree

    def nn(x):
        return cKDTree(x).query(x, k=2)[0][:, 1].mean()

    assert nn(wet[:, 3]) < 0.6 * nn(dry[:, 3])  # tips gathered into clumps


def test_curve_file_round_trip(tmp_path):
    pts, radii = st.grow(np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1)), 2.0, 0.3, 0.15)
    path = tmp_path / "c.txt"
    st.write_curves(str(path), pts, radii)
    blocks = path.read_text().strip("\n").split("\n\n")
    assert len(blocks) == 3
    back = np.array([[list(map(float, ln.split())) for ln in b.split("\n")] for b in blocks])
    assert back.shape == (3, 5, 4)
    assert np.allclose(back[..., :3], pts, atol=1e-7) and np.allclose(back[..., 3], radii)


def test_coat_colour_by_chiang_inverse():
    white = sc.Coat("w", "", eumelanin=0.0, pheomelanin=0.0).colour()
    assert np.allclose(white, 1.0)
    # hand value: beta_n = 0.3 gives f = 5.888 (Chiang et al. 2016, sec. 4.2); sigma_a =
    # 0.15 (0.419) + 0.25 (0.187) = 0.10960 in red: exp(-5.888 sqrt(0.1096)) = 0.1425
    assert abs(sc.COATS["dense"].colour()[0] - 0.1425) < 5e-4
    dark, light = sc.COATS["dark"].colour(), sc.COATS["light"].colour()
    assert all(d < m < li for d, m, li in zip(dark, sc.COATS["dense"].colour(), light))


def test_wet_coat_follows_the_thesis_ratios():
    wc = sc.WetCoat(sc.COATS["dense"], 1.0)
    assert math.isclose(wc.l, 2.448) and math.isclose(wc.rb, 0.36)
    assert wc.lift < sc.LIFT and wc.clump > 0 and wc.longitudinal_roughness < 0.3
    assert all(a < b for a, b in zip(wc.skin, sc.COATS["dense"].skin))
    dry = sc.WetCoat(sc.COATS["dense"], 0.0)
    assert (dry.l, dry.rb, dry.clump, dry.lift) == (2.4, 0.30, 0.0, sc.LIFT)


def test_scene_export_round_trip(tmp_path):
    out = str(tmp_path)
    sm = sc.prepare_shape("sphere", out)
    coat = sc.COATS["dense"]
    sc.write_uniform_png(os.path.join(out, "albedo_dense.png"), coat.colour())
    sc.write_black_png(os.path.join(out, "uniform_wetness.png"))
    cam = dict(sc.CAMERAS["sphere"])
    w, h = 48, 36
    text = sc.scene_toml(sm.mesh_table, cam, w, h, "albedo_dense.png", 1.0, 0.075, "a\nb")
    path = os.path.join(out, "s.toml")
    with open(path, "w") as fh:
        fh.write(text)
    s = jaxfur.load_scene(path)
    assert (s.camera.width, s.camera.height, s.camera.fov_y) == (w, h, cam["fov_y"])
    assert np.allclose(s.camera.eye, cam["eye"]) and np.allclose(s.camera.target, cam["target"])
    assert len(s.lights) == 2
    for light, (d, c) in zip(s.lights, sc.LIGHTS):
        assert np.allclose(light.direction, d) and np.allclose(light.color, c)
    assert (s.fu, s.lift) == (1.0, 0.075)
    assert s.cast_shadows  # the path-traced body shadows its strands
    assert np.allclose(s.mesh.positions, sm.mesh.positions)
    alb = np.asarray(s.albedo).reshape(-1, 3)
    assert np.abs(alb - np.asarray(coat.colour())).max() < 0.01  # 8-bit sRGB
    assert np.asarray(s.wetness_map).max() == 0  # black: every texel follows fu
    assert np.abs(np.asarray(s.mesh.combs) - sc.COMB).max() == 0
    # the camera: the unit sphere at the target projects to a disc of radius
    # tan(asin(1 / d)) / tan(fov_y / 2) * h / 2 pixels
    gb = jaxfur.scene_gbuffer(s)
    d = np.linalg.norm(cam["eye"])
    r = math.tan(math.asin(1 / d)) / math.tan(math.radians(cam["fov_y"] / 2)) * h / 2
    covered = int(np.asarray(gb.mask).sum())
    assert abs(covered - math.pi * r**2) < 0.5 * 2 * math.pi * r  # within half a pixel
    with open(path, "rb") as fh:
        assert tomllib.load(fh)["mesh"]["path"] == "sphere.obj"


def test_manifest_lists_one_fit_per_shape_and_coat():
    sys.path.insert(0, os.path.join(HERE, "..", "benchmarks", "references"))
    import make_references as mk

    made = [
        {"name": f"sphere_dense_{k}", "shape": "sphere", "coat": "dense", "fu": fu}
        for k, fu in (("wet", 1.0), ("dry", 0.0))
    ]
    d = tomllib.loads(mk.manifest_toml(made))
    assert d["fit"] == [
        {
            "name": "sphere_dense",
            "scene": "sphere_dense_dry.toml",
            "targets": ["sphere_dense_dry.npy:fu=0", "sphere_dense_wet.npy:fu=1"],
        }
    ]


def _have_mitsuba():
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        return False
    return True


def _need_mitsuba(request) -> None:
    """Skip a Mitsuba render unless --extensive, Mitsuba and its LLVM are there."""
    if not request.config.getoption("--extensive", default=False):
        pytest.skip("Mitsuba render: only with --extensive")
    if not _have_mitsuba():
        pytest.skip("mitsuba is not installed (pip install '.[references]')")
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        # Dr.Jit's LLVM backend aborts the whole process on Debian's LLVM 15 (MITSUBA.md):
        # an xdist worker crashes instead of the test failing
        pytest.skip("DRJIT_LIBLLVM_PATH is not set (LLVM 19: benchmarks/references/README.md)")


@pytest.mark.extensive
def test_mitsuba_alignment_with_jaxfur_skin(tmp_path, request):
    _need_mitsuba(request)
    import make_references as mk

    sm = sc.prepare_shape("sphere", str(tmp_path))
    res = mk.check_alignment(sm, str(tmp_path), 64, 48)
    assert res["coverage_mismatch_pixels"] == 0
    assert res["normal_max_abs_error"] < 1e-4
    assert res["radiance_mean_abs_error"] < 1e-5  # measured 5e-7 at 320 x 240
    assert res["pixels_over_1e-3"] == 0
    # at most 0.5 % of the interior excluded (the shadow terminator of the facets)
    assert res["pixels_in_cast_shadow"] <= 0.005 * res["pixels_compared"]


@pytest.mark.extensive
def test_cast_shadows_agree_with_mitsubas_ray_tests(tmp_path, request):
    """The G-buffer's visibility (shadow maps) against Mitsuba's ray tests from the same
    surface points on the reference dog (benchmarks/references/visibility_check.py), where
    the skin faces each light in full: they disagree only along shadow edges."""
    _need_mitsuba(request)
    import visibility_check as vc

    out = str(tmp_path)
    sm = sc.prepare_shape("dog", out)
    sc.write_uniform_png(os.path.join(out, "albedo.png"), (0.3, 0.2, 0.1))
    sc.write_black_png(os.path.join(out, "uniform_wetness.png"))
    text = sc.scene_toml(sm.mesh_table, dict(sc.CAMERAS["dog"]), 160, 120, "albedo.png", 0.0, 0.15)
    path = os.path.join(out, "dog.toml")
    with open(path, "w") as fh:
        fh.write(text)
    res = vc.compare(jaxfur.load_scene(path))
    for light in res["lights"]:
        assert light["facing_pixels"] > 300
        assert light["disagree"] <= 0.01  # measured 0.06-0.09 % at 320 x 240
        assert abs(light["shadowed_gl"] - light["shadowed_mitsuba"]) <= 0.01
    assert max(light["shadowed_gl"] for light in res["lights"]) > 0.005  # some shadow


def _cie_L(Y):
    """CIE L* of a relative luminance (the hand formula, not jaxfur's)."""
    return 116 * Y ** (1 / 3) - 16 if Y > (6 / 29) ** 3 else Y * (29 / 3) ** 3


def test_score_against_a_twin_is_zero_for_itself_and_the_hand_delta_for_a_grey_step():
    """``score_fit.score``'s twin columns: a grey disc (lit head-on) against itself scores
    0, against a uniformly brighter grey twin ``|ΔL*|`` by the CIE formula per pixel and
    blurred (a uniform image is its own blur within the mask); a twin of another shape is
    an error naming it."""
    import score_fit

    h = w = 24
    yy, xx = np.mgrid[:h, :w]
    mask = (yy - 11.5) ** 2 + (xx - 11.5) ** 2 < 10**2
    normal = np.zeros((3, h, w))
    normal[2] = 1.0
    lights = (jaxfur.Light(direction=jnp.array([0.0, 0.0, 1.0])),)
    ref = np.where(mask, 0.18, 0.0)[None].repeat(3, 0)
    twin = np.where(mask, 0.25, 0.0)[None].repeat(3, 0)
    same = score_fit.score(ref, ref, mask, normal, lights, twin=ref)
    other = score_fit.score(ref, ref, mask, normal, lights, twin=twin)
    # grey: a* = b* = 0 and Y = the grey, to the rounding of the sRGB matrix's rows against
    # the D65 white (~1e-7)
    want = _cie_L(0.25) - _cie_L(0.18)
    for name in ("all", "lit", "silhouette"):
        assert same[name]["twin"] == 0.0 and same[name]["twin_blurred"] == 0.0
        assert other[name]["twin"] == pytest.approx(want, rel=1e-6)
        assert other[name]["twin_blurred"] == pytest.approx(want, rel=1e-6)
    with pytest.raises(ValueError, match="twin: shape"):
        score_fit.score(ref, ref, mask, normal, lights, twin=twin[:, :-1])
