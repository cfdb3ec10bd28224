"""Model revision 2 in both backends (SPEC 1, 4, 5.2): where each specular form puts the
highlight, the one-sided silhouette rule of closed meshes, and drying read like wetting."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from conftest import pixel_gbuffer
from reference import local_fu, shade_pixel

import jaxfur
from jaxfur import FurParams, Light, WetDry
from jaxfur.gl import rasterize, shade_gl
from jaxfur.render import parity
from jaxfur.scene import Camera, Mesh

BOUND = 1e-4  # the parity contract


# -- where the highlight is (SPEC 1 rev. 2) -------------------------------------------------

# The patch z = 0 seen from EYE; hair combed along +x lying flat (lift 0): T = x. One light
# at L = normalize(0.2, 0, 1), so T.L = t = 0.2 / sqrt(1.04).
EYE = np.array([0.0, -2.4, 2.4])
L_DIR = (0.2, 0.0, 1.0)
T_L = 0.2 / math.sqrt(1.04)


def _peak_x(y: float, sign: float) -> float:
    """By hand: on the patch point P = (x, y, 0), E = (EYE - P) / |EYE - P| and
    T.E = -x / |EYE - P|. The mirror cone T.E = -T.L puts the peak at x > 0, Goldman's
    printed form (T.E = T.L) at x < 0: x^2 = t^2 (x^2 + (y + 2.4)^2 + 2.4^2), so
    x = sign t sqrt((y + 2.4)^2 + 2.4^2) / sqrt(1 - t^2)."""
    return sign * T_L * math.hypot(y + 2.4, 2.4) / math.sqrt(1 - T_L**2)


@pytest.fixture(scope="module")
def patch():
    gb, _ = jaxfur.analytic_scene("patch", 48, comb=(1.0, 0.0, 0.0), lift=0.0, eye=tuple(EYE))
    # the point each pixel sees, from the camera's rays (x and y on the plane z = 0)
    cam = Camera(tuple(EYE), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 30.0, 48, 48)
    d = cam.rays()
    P = EYE[:, None, None] + (-EYE[2] / d[2]) * d
    return gb, P


@pytest.mark.parametrize("specular,sign", [("mirror", 1.0), ("goldman", -1.0)])
@pytest.mark.parametrize("backend", ["jax", "gl"])
def test_each_specular_form_peaks_where_the_hand_computation_says(patch, specular, sign, backend):
    """Specular only (Kd = Kdskin = 0, f_dir = f_surface = 1, alpha_f = 1, no hair shadow):
    the radiance is Ks base^p. In every row the brightest pixel is the one whose patch point
    is nearest the hand-computed peak, on the side of the form's sign, at ~Ks."""
    gb, P = patch
    p = FurParams(
        Kd=0.0, Kdskin=0.0, Ks=1.0, p=400.0, rho_transmit=1.0, rho_surface=0.0, s=0.0,
        D=1e3, ni=1.0, specular=specular,
    )  # fmt: skip
    lights = [Light(L_DIR)]
    img = np.asarray(jaxfur.shade(gb, p, lights)) if backend == "jax" else shade_gl(gb, p, lights)
    lum, m = img[0], np.asarray(gb.mask)
    rows = [i for i in range(48) if m[i].sum() > 20]
    assert len(rows) > 10
    for i in rows:
        cols = np.where(m[i])[0]
        j = cols[np.argmax(lum[i, cols])]
        x_star = _peak_x(P[1, i, cols].mean(), sign)
        spacing = np.abs(np.diff(P[0, i, cols])).max()
        assert abs(P[0, i, j] - x_star) <= spacing, (i, P[0, i, j], x_star)
        assert np.sign(P[0, i, j]) == sign
        assert lum[i, j] > 0.9  # base ~ 1 at the peak: Ks
        # and the other form's peak is dark in this form
        k = cols[np.argmin(np.abs(P[0, i, cols] - _peak_x(P[1, i, cols].mean(), -sign)))]
        assert lum[i, k] < 1e-3


def test_mirror_form_has_no_retro_reflection_veil():
    """With the light at the eye (E = L) the printed form is at its peak on every hair
    (base = 1: the grey veil of SPEC 1); the mirror form peaks only where T is
    perpendicular to L (T.L = T.E = 0). By hand, T at 60 degrees from E = L: goldman base
    = cos(0) = 1, mirror base = -cos(60 + 60 degrees) = 0.5."""
    T = [math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))]
    gb = pixel_gbuffer([0, 0, 1], T, [0, 0, 1])
    out = {}
    for form in ("goldman", "mirror"):
        p = FurParams(Kd=0.0, Kdskin=0.0, Ks=1.0, p=10.0, rho_surface=0.0, s=0.0, specular=form)
        p = p.replace(D=1e3, ni=1.0).astype(jnp.float64)
        out[form] = float(jaxfur.shade(gb, p, [Light((0.0, 0.0, 1.0))])[0, 0, 0])
    assert out["goldman"] == pytest.approx(1.0, rel=1e-12)
    assert out["mirror"] == pytest.approx(0.5**10, rel=1e-12)


# -- one-sided closed meshes (SPEC 4 rev. 2) --------------------------------------------------


@pytest.fixture(scope="module")
def ball():
    """A coarse closed icosphere with smooth normals: at its silhouette, interpolated
    normals of front-facing triangles face away from the eye."""
    s = trimesh.creation.icosphere(subdivisions=1)
    v = np.asarray(s.vertices, np.float32)
    mesh = Mesh(
        v, v / np.linalg.norm(v, axis=1, keepdims=True), None, np.asarray(s.faces, np.uint32)
    )
    mesh = mesh.with_comb((0.0, -1.0, 0.0))
    cam = Camera((0.0, 0.3, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 48, 48)
    return mesh, cam


def _EN(gb):
    N, E = np.asarray(gb.normal), np.asarray(gb.view)
    N = N / np.maximum(np.linalg.norm(N, axis=0), 1e-30)
    E = E / np.maximum(np.linalg.norm(E, axis=0), 1e-30)
    return (N * E).sum(0)


def test_closed_meshes_are_shaded_one_sided(ball):
    """The G-buffer pass does not flip N (E.N <= 0 in the silhouette band); there
    alpha_f(E) = 1: pure hair radiance, the skin does not show, in both backends; the
    float64 reference agrees. Two-sided (open meshes) flips N toward the eye."""
    mesh, cam = ball
    gb = rasterize(mesh, cam, (0.4, 0.25, 0.1), lift=0.0)
    m = np.asarray(gb.mask)
    band = m & (_EN(gb) <= 0)
    front = m & (_EN(gb) > 0.3)
    assert band.sum() >= 10 and front.sum() > 100
    flipped = rasterize(mesh, cam, (0.4, 0.25, 0.1), lift=0.0, two_sided=True)
    assert (_EN(flipped)[np.asarray(flipped.mask)] >= -1e-6).all()

    lights = [Light((0.3, 0.8, 0.6)), Light((-0.8, 0.3, -0.5), (0.3, 0.3, 0.4))]
    wd = jaxfur.preset("brown_dachshund")
    black_skin = dataclasses.replace(gb, skin=jnp.zeros_like(gb.albedo))
    for backend in ("jax", "gl"):
        shade = (
            (lambda *a, **k: np.asarray(jaxfur.shade(*a, **k))) if backend == "jax" else shade_gl
        )
        a = shade(gb, wd, lights, fu=0.5)
        b = shade(black_skin, wd, lights, fu=0.5)
        assert np.abs(a - b)[:, band].max() == 0.0, backend  # no skin in the band
        assert np.abs(a - b)[:, front].max() > 1e-4, backend  # the skin shows elsewhere
    # the float64 reference at a few band pixels (E.N <= 0 -> alpha_f(E) = 1)
    P = wd.at(0.5)
    pd = {n: float(getattr(P, n)) for n in jaxfur.FIELDS}
    ls = [
        (np.asarray(x.direction, float).tolist(), np.asarray(x.color, float).tolist())
        for x in lights
    ]
    a = np.asarray(jaxfur.shade(gb, wd, lights, fu=0.5))
    planes = [np.asarray(x, np.float64) for x in (gb.normal, gb.tangent, gb.view, gb.albedo)]
    for i, j in list(zip(*np.where(band)))[:6]:
        ref = shade_pixel(*(x[:, i, j].tolist() for x in planes), pd, ls)
        np.testing.assert_allclose(a[:, i, j], ref, rtol=2e-5, atol=1e-6)


def test_realtime_renderer_is_one_sided_too(ball):
    """The realtime path (same G-buffer pass, packed targets) on the closed ball: parity
    holds, and its G-buffer has the unflipped silhouette band."""
    mesh, cam = ball
    sc = jaxfur.Scene(
        mesh=mesh, camera=cam, lights=(Light((0.3, 0.8, 0.6)),), fur=jaxfur.preset("tiger"),
        fu=0.3, albedo=np.asarray((0.5, 0.3, 0.1), np.float32),
    )  # fmt: skip
    assert parity(sc)["max_abs_error"] <= BOUND
    assert parity(dataclasses.replace(sc, two_sided=True))["max_abs_error"] <= BOUND
    from jaxfur.gl import RealtimeRenderer

    for two_sided, has_band in ((False, True), (True, False)):
        with RealtimeRenderer(dataclasses.replace(sc, two_sided=two_sided)) as r:
            r.draw()
            gb = r.gpass.read()
        band = np.asarray(gb.mask) & (_EN(gb) < -1e-6)
        assert band.any() == has_band


# -- drying reads the drying map like a wetness map (SPEC 5.2 rev. 2) -----------------------


@pytest.mark.parametrize("explicit", [True, False])
def test_drying_hand_values_in_both_backends(explicit):
    """Drying map values d and fu = 0.8; by hand from SPEC 5.2, fu_local = clamp(1 - 0.2 /
    w(d), 0, 1): d = 255 -> 0 (wet first, dry first), d = 0 -> 0.8 (wet last, dry last),
    d = 150 -> 1 - 0.2 / 0.5 = 0.6, d = 100 -> 1 - 0.2 / 0.75. Without a drying map the
    inverted wetness map (255 - m) is used: the same values."""
    d255 = np.array([255.0, 0.0, 150.0, 100.0])
    hand = [0.0, 0.8, 0.6, 1 - 0.2 / 0.75]
    for d, h in zip(d255, hand):
        assert local_fu(0.8, d / 255) == pytest.approx(h, abs=1e-12)
    k = len(d255)
    N, T, E = [[0, 0, 1]] * k, [[1, 0, 0.2]] * k, [[0, 0.3, 1]] * k
    maps = {"drying": d255 / 255} if explicit else {"wetness": 1 - d255 / 255}
    gb = pixel_gbuffer(N, T, E, dtype=jnp.float32, **maps)
    plain = pixel_gbuffer(N, T, E, dtype=jnp.float32)
    wd, lights = WetDry.default(), [Light((0.3, 0.2, 1.0))]
    a = np.asarray(jaxfur.shade(gb, wd, lights, fu=0.8, drying=True))
    b = shade_gl(gb, wd, lights, fu=0.8, drying=True)
    for i, h in enumerate(hand):
        want_jax = np.asarray(jaxfur.shade(plain, wd.at(h), lights))[:, 0, i]
        want_gl = shade_gl(plain, wd.at(h), lights)[:, 0, i]
        np.testing.assert_allclose(a[:, 0, i], want_jax, atol=2e-7)
        np.testing.assert_allclose(b[:, 0, i], want_gl, atol=2e-7)


# -- normals from the mesh file (SPEC 4 rev. 2) ----------------------------------------------


def test_normals_come_from_the_file_when_it_has_them(tmp_path):
    """A square with authored normals tilted to (0.6, 0, 0.8): they reach the G-buffer; the
    same square without normals gets the geometry's +z."""
    v = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
    (tmp_path / "authored.obj").write_text(
        v + "vn 0.6 0 0.8\n" + "f 1//1 2//1 3//1\nf 1//1 3//1 4//1\n"
    )
    (tmp_path / "plain.obj").write_text(v + "f 1 2 3\nf 1 3 4\n")
    cam = Camera((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 16, 16)
    for name, want in (("authored", [0.6, 0.0, 0.8]), ("plain", [0.0, 0.0, 1.0])):
        mesh = jaxfur.load_mesh(tmp_path / f"{name}.obj").with_comb((0.0, 1.0, 0.0))
        np.testing.assert_allclose(
            mesh.normals, np.broadcast_to(want, mesh.normals.shape), atol=1e-6
        )
        gb = rasterize(mesh, cam, (0.5, 0.5, 0.5))
        m = np.asarray(gb.mask)
        assert m.mean() > 0.5
        np.testing.assert_allclose(
            np.asarray(gb.normal)[:, m].T, np.broadcast_to(want, (m.sum(), 3)), atol=1e-6
        )
