"""Fits that see through a texture the model does not draw (``fit(texture_sigma=)``,
``fitting._texture``): the Jensen gap by hand, the corrected targets, and the fit."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxfur.fitting import fit
from jaxfur.fitting._texture import PHOTO_TEXTURE_PX, jensen_gap, photo_defaults, texture_targets
from jaxfur.model import linear_to_lab


def _lab(rgb):
    return np.asarray(linear_to_lab(jnp.asarray(rgb, jnp.float64)))


def _checker(h, w):
    yy, xx = np.mgrid[:h, :w]
    return np.where((yy + xx) % 2 == 0, 1.0, -1.0)


A, B = np.array([0.30, 0.12, 0.05]), np.array([0.10, 0.04, 0.02])


def test_the_gap_of_a_fine_checker_by_hand():
    """A 1-pixel checker of colours a and b: away from the mask's edge a Gaussian of 3 px
    leaves its mean (the checker's frequency is attenuated by exp(-2 pi^2 sigma^2 / 2)
    along each axis, ~1e-39), so the gap is Lab((a + b) / 2) - (Lab(a) + Lab(b)) / 2: in
    L* > 0, the cube root being concave. A constant image has none."""
    h, w = 40, 40
    c = _checker(h, w)[None]
    img = np.where(c > 0, A[:, None, None], B[:, None, None])
    mask = np.ones((h, w), bool)
    want = _lab((A + B) / 2) - (_lab(A) + _lab(B)) / 2
    gap = jensen_gap(img, mask, 3.0)
    inner = gap[:, 12:-12, 12:-12].reshape(3, -1)
    assert np.abs(inner - want[:, None]).max() < 2e-4  # float32 CIELAB of the images
    assert want[0] > 1.0  # a real gap: over one L* unit
    flat = np.broadcast_to(A[:, None, None], (3, h, w))
    assert np.abs(jensen_gap(flat, mask, 3.0)).max() < 1e-4


def test_corrected_targets_meet_the_local_mean_colour():
    """A smooth colour c (the model's render) under a multiplicative checker 1 +- 0.5 (the
    target): the corrected target's CIELAB averages, pixel pair by pixel pair, to Lab(c),
    where the plain target's averages below it; the model's own gap is taken out, so a
    target equal to its render is left as it is; outside the mask nothing changes."""
    h, w = 32, 32
    c = np.broadcast_to(A[:, None, None], (3, h, w))
    target = c * (1 + 0.5 * _checker(h, w))[None]
    mask = np.zeros((1, h, w), bool)
    mask[:, 2:-2, 2:-2] = True
    got, largest = texture_targets(target[None], c[None], mask, 3.0)
    got = got[0]
    lab = _lab(got)[:, 10:-10, 10:-10].reshape(3, -1, 2).mean(axis=(1, 2))
    plain = _lab(target)[:, 10:-10, 10:-10].reshape(3, -1, 2).mean(axis=(1, 2))
    assert np.abs(lab - _lab(A)).max() < 2e-3
    assert plain[0] < _lab(A)[0] - 1.0
    assert largest > 1.0  # ΔE: the texture's gap
    same, none = texture_targets(target[None], target[None], mask, 3.0)
    assert np.abs(same[0] - target).max() < 1e-6 and none < 1e-5  # float32 rounding only
    assert (got[:, ~mask[0]] == target.astype(np.float32)[:, ~mask[0]]).all()


def test_photo_defaults_and_the_checks():
    assert photo_defaults(None, None, None, "photo") == ("huber", PHOTO_TEXTURE_PX)
    assert photo_defaults(None, None, "linear", "photo") == ("huber", 0.0)
    assert photo_defaults(None, None, None, "render") == ("l2", 0.0)
    assert photo_defaults("l2", 0.0, None, "photo") == ("l2", 0.0)
    with pytest.raises(ValueError, match="texture_sigma = -1.0: expected a sigma >= 0"):
        photo_defaults(None, -1.0, None, "photo")
    with pytest.raises(ValueError, match="texture_sigma = nan"):
        photo_defaults(None, float("nan"), None, "photo")
    with pytest.raises(ValueError, match="needs space='lab'"):
        photo_defaults(None, 3.0, "linear", "render")


@pytest.mark.extensive
def test_a_fit_sees_through_a_texture(tiger_fit_problem):
    """The tiger's renders under a 1-pixel checker 1 +- 0.5 (mean 1: a texture the model
    does not draw), only the albedo factor free from the truth: compared pixel by pixel in
    CIELAB the fit comes out 9-13 % dark (Jensen: ((1.5^(1/3) + 0.5^(1/3)) / 2)^3 = 0.87
    where the cube root holds); with ``texture_sigma`` within 1.5 % of 1 in each channel
    (measured 0.2-0.6 %), as a fit in linear RGB is."""
    sc, gb, truth, targets = tiger_fit_problem
    h, w = targets.shape[-2:]
    tex = np.asarray(targets) * (1 + 0.5 * _checker(h, w))[None, None]
    kw = dict(free=("albedo",), space="lab", loss="l2")
    plain = fit(gb, sc.lights, tex, [0.0, 1.0], truth, texture_sigma=0.0, **kw)
    counts = []
    seen = fit(
        gb, sc.lights, tex, [0.0, 1.0], truth, texture_sigma=3.0, **kw,
        progress=lambda i, n, losses, done: counts.append((i, n)),
    )  # fmt: skip
    # one count through both solves: up by one a step, to the whole fit's steps
    assert [i for i, _ in counts] == list(range(1, seen.steps + 1)), counts
    assert all(i <= n for i, n in counts)
    assert np.all(np.asarray(plain.factors["albedo"]) < 0.92), plain.factors
    assert np.abs(np.asarray(seen.factors["albedo"]) - 1).max() < 0.015, seen.factors
    assert seen.options["texture_sigma"] == 3.0 and len(seen.options["texture_passes"]) == 2
    assert seen.steps == sum(p["steps"] for p in seen.options["texture_passes"])
    # the renders themselves hold no texture: one solve, and the report says why
    once = fit(gb, sc.lights, np.asarray(targets), [0.0, 1.0], truth, texture_sigma=3.0, **kw)
    assert len(once.options["texture_passes"]) == 1, once.options
    assert once.options["texture_passes"][0]["steps"] == once.steps
    assert "no texture" in once.options["texture_note"], once.options


@pytest.mark.extensive
def test_a_first_solve_that_renders_no_finite_image_stands(tiger_fit_problem, monkeypatch):
    """Nothing to correct the targets by: no second solve (whose targets would hold NaN),
    the first's result, and the report says why."""
    import jaxfur.fitting._texture as texture_module

    sc, gb, truth, targets = tiger_fit_problem

    def not_finite(*args):
        return np.full((2, 3, *targets.shape[-2:]), np.nan)

    monkeypatch.setattr(texture_module, "fitted_images", not_finite)
    kw = dict(free=("albedo",), space="lab", loss="l2")
    res = fit(gb, sc.lights, np.asarray(targets), [0.0, 1.0], truth, texture_sigma=3.0, **kw)
    assert "not finite" in res.options["texture_note"] and res.converged
    assert [p["steps"] for p in res.options["texture_passes"]] == [res.steps]


def test_the_two_solves_show_one_count():
    """``_counted``: the second solve's steps, and its most steps, go on from the first's
    last step; the first's progress is passed as it is."""
    from jaxfur.fitting._fit import _counted

    calls = []

    def record(*a):
        calls.append(a)

    second = _counted(record, 14)
    second(1, 100, [0.2], 0)
    second(13, 100, [0.1], 1)
    assert calls == [(15, 114, [0.2], 0), (27, 114, [0.1], 1)]
    assert _counted(record, 0) is record and _counted(None, 14) is None
