"""What a fit could not explain (issue 11.5): ΔE*ab, the regions of a view, their
statistics, and the files ``jaxfur fit`` writes with them."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.cli import main
from jaxfur.fitting._regions import (
    KEY_LIT_COS,
    REGIONS,
    SILHOUETTE_PX,
    blur_within,
    delta_e,
    diagnose,
    heat,
    lab,
    region_stats,
    regions,
)


def test_lab_is_the_models_cielab():
    rgb = np.random.default_rng(0).uniform(0, 1.2, size=(3, 7, 5))
    ref = np.asarray(jaxfur.linear_to_lab(jnp.asarray(rgb)))
    assert np.max(np.abs(lab(rgb) - ref)) <= 1e-10


def test_delta_e_by_hand():
    white, black = np.ones((3, 1, 1)), np.zeros((3, 1, 1))
    # L* 100 vs 0 (the sRGB matrix's Y row sums to 1 + 1e-7: L* of white is 100 + 4e-6)
    assert delta_e(white, black)[0, 0] == pytest.approx(100.0, abs=1e-5)
    assert delta_e(white, white)[0, 0] == 0
    grey18 = np.full((3, 1, 1), 0.18)  # L* of 18 % grey is 49.5 (CIE: 116 0.18^(1/3) - 16)
    assert delta_e(grey18, black)[0, 0] == pytest.approx(116 * 0.18 ** (1 / 3) - 16, abs=1e-5)


def test_the_regions_of_a_lit_sphere(sphere64):
    gb, lights = sphere64.gbuffer, sphere64.lights
    target = np.asarray(jaxfur.shade(gb, jaxfur.WetDry.default(), lights, fu=0.0))
    m = np.asarray(gb.mask)
    reg = regions(np.asarray(gb.normal), m, lights, target)
    assert set(reg) == set(REGIONS)
    band = reg["silhouette"]
    assert not (reg["lit"] & reg["shadowed"]).any()
    assert not ((reg["lit"] | reg["shadowed"]) & band).any()  # the outline has its own
    key = max(lights, key=lambda li: float(np.sum(np.asarray(li.color))))
    L = np.asarray(key.direction, np.float64) / np.linalg.norm(key.direction)
    n = np.asarray(gb.normal, np.float64)
    nl = np.tensordot(L, n / np.linalg.norm(n, axis=0, keepdims=True), axes=1)
    assert np.array_equal(reg["lit"], m & ~band & (nl > KEY_LIT_COS))
    assert np.array_equal(reg["shadowed"], m & ~band & (nl <= 0))
    assert reg["lit"].any()
    # the band: every pixel within SILHOUETTE_PX steps of the outside, no other
    outside = ~np.pad(m, SILHOUETTE_PX + 1)
    near = np.zeros_like(outside)
    ys, xs = np.nonzero(outside)
    for dy in range(-SILHOUETTE_PX, SILHOUETTE_PX + 1):
        for dx in range(-SILHOUETTE_PX, SILHOUETTE_PX + 1):
            if abs(dy) + abs(dx) <= SILHOUETTE_PX:
                yy, xx = ys + dy, xs + dx
                ok = (yy >= 0) & (yy < near.shape[0]) & (xx >= 0) & (xx < near.shape[1])
                near[yy[ok], xx[ok]] = True
    p = SILHOUETTE_PX + 1
    assert np.array_equal(reg["silhouette"], m & near[p:-p, p:-p])
    n = reg["highlights"].sum()
    assert 0.04 * m.sum() <= n <= 0.07 * m.sum()  # the brightest 5 % (ties aside)
    # by the blurred target: one glint in the darkest place, the brightest pixel of all,
    # is not a highlight band (its blur is 1/(18 pi) of it)
    Y = np.where(m & ~band, target.sum(axis=0), np.inf)
    y, x = np.unravel_index(np.argmin(Y), Y.shape)
    spiked = target.copy()
    spiked[:, y, x] = 1.5 * target.max()
    assert not regions(np.asarray(gb.normal), m, lights, spiked)["highlights"][y, x]


def test_region_statistics_and_the_heat_map():
    rng = np.random.default_rng(2)
    target = rng.uniform(0.1, 0.5, size=(3, 20, 30))
    fitted = target.copy()
    fitted[:, :, 15:] *= 1.2  # the right half is off
    m = np.ones((20, 30), bool)
    masks = {"all": m, "left": m & (np.arange(30) < 15), "right": m & (np.arange(30) >= 15)}
    st = region_stats(fitted, target, masks, m)
    assert st["left"]["mean_dE"] == 0 and st["right"]["mean_dE"] > 1
    assert st["all"]["mean_dE"] == pytest.approx(st["right"]["mean_dE"] / 2)
    assert st["right"]["fit_L"] > st["right"]["target_L"]
    const = np.full((3, 20, 30), 0.3)
    inside = m & (np.arange(30) < 20)
    assert np.allclose(blur_within(const, inside)[:, inside], 0.3)  # no darkening at the edge
    hm = heat(np.array([[0.0, 20.0, 5.0]]), np.array([[True, True, False]]))
    assert hm[0, 0].tolist() == [0, 0, 0] and hm[0, 1].tolist() == [255, 255, 255]
    assert hm[0, 2].tolist() == [128, 128, 128]


def test_statistics_on_the_box_are_the_whole_images():
    """region_stats and delta_e(mask=) work on a bounding box only: the same numbers as
    the whole-image formulas written out here, for regions inside the object and for one
    that reaches beyond it (its pixels outside the object still count)."""
    rng = np.random.default_rng(5)
    h, w = 26, 33
    target, fitted = rng.uniform(0.02, 0.8, size=(2, 3, h, w))
    om = np.zeros((h, w), bool)
    om[6:17, 9:24] = rng.uniform(size=(11, 15)) > 0.2
    outside = np.zeros((h, w), bool)
    outside[20:24, 1:5] = True  # beyond the object's box
    masks = {"all": om, "part": om & (np.arange(w) < 15), "beyond": outside | om,
             "empty": np.zeros((h, w), bool)}  # fmt: skip
    lab_f, lab_t = lab(fitted), lab(target)
    de = np.sqrt(np.sum((lab_f - lab_t) ** 2, axis=0))  # every pixel, no box
    bf, bt = lab(blur_within(fitted, om)), lab(blur_within(target, om))
    de_b = np.sqrt(np.sum((bf - bt) ** 2, axis=0))
    st = region_stats(fitted, target, masks, om)
    assert st["empty"] == {"pixels": 0}
    for name in ("all", "part", "beyond"):
        m = masks[name]
        want = {"pixels": int(m.sum()), "mean_dE": de[m].mean(),
                "p95_dE": np.quantile(de[m], 0.95), "blurred_mean_dE": de_b[m].mean(),
                "target_L": lab_t[0][m].mean(), "fit_L": lab_f[0][m].mean()}  # fmt: skip
        assert st[name].keys() == want.keys()
        for k, v in want.items():
            assert st[name][k] == pytest.approx(v, rel=1e-12, abs=1e-12), (name, k)
    boxed = delta_e(fitted, target, om)
    r, c = np.nonzero(om)
    inside = np.zeros((h, w), bool)
    inside[r.min() : r.max() + 1, c.min() : c.max() + 1] = True
    assert np.array_equal(boxed[inside], de[inside]) and not boxed[~inside].any()
    assert not delta_e(fitted, target, np.zeros((h, w), bool)).any()


@pytest.mark.extensive  # the statistics and heat map above; the files: test_bad_input.py
def test_the_fit_command_writes_what_it_could_not_explain(tmp_path, tiger_fit_problem):
    """A fit that runs out of steps still writes params.json (issue 11: it did not), and
    per target a ΔE map, a reference | fit | ΔE figure and the region statistics."""
    from PIL import Image

    sc, gb, truth, targets = tiger_fit_problem
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 48\nheight = 36\n")
    for i in range(2):
        np.save(tmp_path / f"t{i}.npy", np.asarray(targets[i]))
    out = tmp_path / "out"
    code = main(["fit", "--scene", str(scene), "--target", f"{tmp_path / 't0.npy'}:fu=0",
                 "--target", f"{tmp_path / 't1.npy'}:fu=1", "--params", "Kd,Ks",
                 "--max-steps", "1", "--out", str(out), "--no-compile-cache"])  # fmt: skip
    assert code == 1  # not converged in one step
    rep = json.loads((out / "report.json").read_text())
    assert not rep["converged"] and (out / "params.json").exists()
    jaxfur.WetDry.load(out / "params.json")  # a valid parameter file
    assert len(rep["regions"]) == 2 and set(rep["regions"][0]) == set(REGIONS)
    for i in range(2):
        assert Image.open(out / f"residual_{i}.png").size == (48, 36)
        assert Image.open(out / f"compare_{i}.png").size == (3 * 48, 36)
    assert rep["regions"][0]["all"]["pixels"] == int(np.asarray(gb.mask).sum())


def test_blur_within_is_the_normalised_gaussian_convolution():
    """Against the same convolution done another way: a zero-padded 2-D FFT of the 3-sigma
    kernel, on a mask that touches two image edges and has an island far from the rest
    (blur_within works on the mask's bounding box only)."""
    rng = np.random.default_rng(4)
    h, w, sigma = 23, 31, 1.5
    img = rng.uniform(size=(2, h, w))
    m = np.zeros((h, w), bool)
    m[:6, :9] = True
    m[14:19, 25:28] = rng.uniform(size=(5, 3)) > 0.3
    half = int(np.ceil(3 * sigma))
    t = np.arange(-half, half + 1)
    k1 = np.exp(-0.5 * (t / sigma) ** 2)
    k2 = np.outer(k1, k1) / k1.sum() ** 2
    H, W = h + 2 * half, w + 2 * half

    def conv(x):  # full linear convolution, cropped to the image ("same", zeros outside)
        f = np.fft.irfft2(np.fft.rfft2(x, (H, W)) * np.fft.rfft2(k2, (H, W)), (H, W))
        return f[half : half + h, half : half + w]

    num = np.stack([conv(c * m) for c in img])
    den = conv(m.astype(float))
    expect = np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0)
    got = blur_within(img, m, sigma)
    # a reached pixel's den is at least the kernel's corner (1e-6 here): the FFT's 1e-16
    # rounding is divided by it
    far = den < 1e-9
    assert np.max(np.abs(got - expect)[:, ~far]) <= 1e-9
    assert far.any() and (got[:, far] == 0).all()  # beyond the kernel's reach: 0


def test_diagnose_is_delta_e_and_the_region_stats(sphere64):
    """``diagnose`` (what ``jaxfur fit`` writes) computes each map once: the same numbers as
    ``delta_e`` on the object's pixels (0 elsewhere) and ``region_stats`` of ``regions``,
    each on its own."""
    gb, lights = sphere64.gbuffer, sphere64.lights
    target = np.asarray(jaxfur.shade(gb, jaxfur.WetDry.default(), lights, fu=0.0), np.float64)
    rng = np.random.default_rng(3)
    fitted = target * rng.uniform(0.8, 1.2, size=target.shape)
    om = np.asarray(gb.mask) & (rng.uniform(size=target.shape[1:]) > 0.1)
    de, st = diagnose(fitted, target, np.asarray(gb.normal), om, lights)
    assert np.array_equal(de, np.where(om, delta_e(fitted, target, om), 0.0))
    want = region_stats(fitted, target, regions(np.asarray(gb.normal), om, lights, target), om)
    assert st == want
    empty = np.zeros_like(om)
    de0, st0 = diagnose(fitted, target, np.asarray(gb.normal), empty, lights)
    assert not de0.any() and all(v == {"pixels": 0} for v in st0.values())


def test_along_is_the_float64_contraction():
    """``_regions._along`` (no BLAS call) is ``tensordot(v, planes, 1)`` to rounding."""
    from jaxfur.fitting import _regions

    rng = np.random.default_rng(1)
    planes, v = rng.normal(size=(3, 7, 9)), rng.normal(size=3)
    want = np.tensordot(v, planes, axes=1)
    bound = 4 * np.finfo(np.float64).eps * np.tensordot(np.abs(v), np.abs(planes), axes=1)
    assert (np.abs(_regions._along(v, planes) - want) <= bound).all()
