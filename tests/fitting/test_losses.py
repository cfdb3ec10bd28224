"""Losses for real images (issue 11.4) and the unknowns they need (11.2): robust IRLS,
blurred residuals, pyramids, sandwich standard errors, albedo and skin factors by
variable projection."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fitting import fit, stack_views
from jaxfur.fitting._losses import (
    PHOTO_POOL_PX,
    default_pool,
    pool_gbuffer,
    pool_masks,
    pooled,
    rho,
    weight,
)

KDKSP = ("Kd", "Ks", "p")


@pytest.fixture(scope="module")
def problem(tiger_fit_problem):
    sc, gb, truth, targets = tiger_fit_problem
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(
        base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0)
    )
    return sc, gb, truth, np.asarray(targets), start


def _err(res, truth, keys=("Kd", "Ks", "p")):
    out = 0.0
    for side in ("dry", "wet"):
        for k in keys:
            a = float(getattr(getattr(res.params, side), k))
            b = float(getattr(getattr(truth, side), k))
            out = max(out, abs(a - b) / b)
    return out


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_irls_weights_are_the_losses_derivative(loss):
    r = jnp.array([-3.0, -0.5, -1e-3, 1e-3, 0.2, 0.7, 5.0])
    d = 0.4
    g = jax.vmap(jax.grad(lambda x: rho(x, d, loss)))(r)
    assert np.allclose(weight(r, d, loss), g / r, rtol=1e-12)
    assert np.allclose(rho(r[2:4], d, loss), 0.5 * r[2:4] ** 2, rtol=1e-5)  # l2 near 0
    if loss == "huber":  # linear tails: rho(5) = d (5 - d/2)
        assert float(rho(jnp.array(5.0), d, loss)) == pytest.approx(d * (5 - d / 2))
    else:  # Cauchy: d²/2 log(1 + (r/d)²)
        assert float(rho(jnp.array(5.0), d, loss)) == pytest.approx(
            d * d / 2 * np.log1p((5 / d) ** 2)
        )


def test_a_robust_loss_sees_through_outliers(problem):
    """5 % of the object's pixels replaced by white (specks no model explains): Huber by
    IRLS recovers the parameters far better than least squares."""
    sc, gb, truth, targets, start = problem
    rng = np.random.default_rng(1)
    spoiled = targets.copy()
    m = np.asarray(gb.mask)
    ys, xs = np.nonzero(m)
    pick = rng.choice(len(ys), size=len(ys) // 20, replace=False)
    spoiled[:, :, ys[pick], xs[pick]] = 1.0
    l2 = fit(gb, sc.lights, spoiled, [0.0, 1.0], start, free=KDKSP)
    hub = fit(gb, sc.lights, spoiled, [0.0, 1.0], start, free=KDKSP, loss="huber")
    assert hub.converged, hub.message
    assert _err(hub, truth) < 0.02 and _err(l2, truth) > 5 * _err(hub, truth)
    assert hub.options["loss"] == "huber" and hub.options["robust_scale"] > 0


def test_a_pooled_residual_is_the_block_mean_weighted_by_its_pixels():
    """``pooled``: over each 4 x 4 block the squares sum to ``(sum m r)² / sum m`` (hand
    formula, float64), a block the mask misses is 0, and Huber of the spread values is
    Huber of the block's value with its scale times 4."""
    rng = np.random.default_rng(3)
    r = rng.normal(size=(2, 3, 8, 12))
    m = (rng.random((2, 1, 8, 12)) < 0.7).astype(np.float64)
    m[0, :, :4, :4] = 0  # a block no pixel of the mask is in
    p = np.asarray(pooled(jnp.asarray(r * m), jnp.asarray(m), 4))
    d = 0.3
    for y in range(0, 8, 4):
        for x in range(0, 12, 4):
            blk = (slice(None), slice(None), slice(y, y + 4), slice(x, x + 4))
            num = (r * m)[blk].sum(axis=(-2, -1))  # (2, 3)
            den = np.broadcast_to(m[blk], r[blk].shape).sum(axis=(-2, -1))
            want = np.where(den > 0, num**2 / np.where(den > 0, den, 1), 0.0)
            got = (p[blk] ** 2).sum(axis=(-2, -1))
            assert np.allclose(got, want, rtol=1e-12, atol=1e-300)
            value = np.where(den > 0, num / np.sqrt(np.where(den > 0, den, 1)), 0.0)
            spread = np.asarray(rho(jnp.asarray(p[blk]), d, "huber")).sum(axis=(-2, -1))
            block = np.asarray(rho(jnp.asarray(value), 4 * d, "huber"))
            assert np.allclose(spread, block, rtol=1e-12)
    assert not p[0, :, :4, :4].any()


def test_the_pool_a_fit_takes_by_default():
    """8 x 8 for a photo without a blur, else per pixel; a given one is checked."""
    assert PHOTO_POOL_PX == 8
    assert default_pool(None, 0.0, "photo") == 8 and default_pool(None, 2.0, "photo") == 1
    assert default_pool(None, 0.0, "render") == 1 and default_pool(2, 0.0, "render") == 2
    for bad in (3, 16, 0, True, 2.5):
        with pytest.raises(ValueError, match="pool = .*expected a block side of 1, 2, 4, 8"):
            default_pool(bad, 0.0, "photo")
    with pytest.raises(ValueError, match="pool = 4 with blur = 1.5: choose one"):
        default_pool(4, 1.5, "photo")


@pytest.mark.extensive
def test_a_pooled_residual_finds_the_same_answer(problem):
    """On exact renders a pooled residual (4 x 4 blocks) recovers the truth as the
    per-pixel one does (the default suite: its normal equations against the explicit
    Jacobian, test_normal_equations.py)."""
    sc, gb, truth, targets, start = problem
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=KDKSP, pool=4)
    assert res.converged and _err(res, truth) < 1e-3 and res.options["pool"] == 4


@pytest.mark.extensive
def test_blurred_residuals_and_a_pyramid_find_the_same_answer(problem):
    sc, gb, truth, targets, start = problem
    blurred = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=KDKSP, blur=1.5)
    pyr = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=KDKSP, pyramid=2)
    assert blurred.converged and _err(blurred, truth) < 1e-3
    assert pyr.converged and _err(pyr, truth) < 1e-3
    assert [lv["size"] for lv in pyr.levels] == [[24, 18], [48, 36]]


def test_pooling_keeps_only_fully_covered_pixels(problem):
    sc, gb, *_ = problem
    half = pool_gbuffer(gb)
    assert half.shape == (18, 24)
    m = np.asarray(gb.mask)
    blocks = m.reshape(18, 2, 24, 2)
    assert np.array_equal(np.asarray(half.mask), blocks.all(axis=(1, 3)))
    assert np.array_equal(pool_masks(m.astype(float)) > 0, blocks.all(axis=(1, 3)))
    # the pooled normal is the mean of the four (the shader renormalises it)
    assert np.allclose(half.normal[:, 3, 5], np.asarray(gb.normal)[:, 6:8, 10:12].mean((1, 2)))
    # every plane is pooled: the cast shadows' (one a light) too
    vis = np.random.default_rng(0).uniform(0, 1, (2, 36, 48))
    half = pool_gbuffer(dataclasses.replace(gb, visibility=jnp.asarray(vis, gb.dtype)))
    assert half.visibility.shape == (2, 18, 24)
    assert np.allclose(half.visibility[1, 3, 5], vis[1, 6:8, 10:12].mean())


def test_pooling_a_g_buffer_stacked_per_view(problem):
    """Several views (each target its own scene: ``stack_views``) pool view by view; the
    CLI's ``--pyramid`` with ``:scene=`` targets failed on the stacked shape."""
    sc, gb, *_ = problem
    flipped = eqx.tree_at(lambda g: g.normal, gb, -gb.normal)
    stacked, _ = stack_views([gb, flipped], [sc.lights, sc.lights])
    half = pool_gbuffer(stacked)
    assert half.normal.shape == (2, 3, 18, 24) and half.mask.shape == (2, 18, 24)
    for i, one in enumerate((gb, flipped)):
        ref = pool_gbuffer(one)
        for name in ("normal", "tangent", "view", "albedo", "mask"):
            assert np.array_equal(np.asarray(getattr(half, name))[i], getattr(ref, name))


def test_sandwich_and_gauss_newton_agree_under_white_noise(problem):
    """With independent noise the sandwich estimator agrees with Gauss-Newton (both
    estimate the same covariance); with errors correlated over many pixels (a smooth
    shading error the model cannot explain) the sandwich is the larger: it counts tiles,
    not pixels, as the independent units."""
    sc, gb, truth, targets, start = problem
    m = np.asarray(gb.mask)
    noisy = targets + 0.01 * np.random.default_rng(0).normal(size=targets.shape) * m
    res = fit(gb, sc.lights, noisy, [0.0, 1.0], start, free=KDKSP)
    ratio = [res.std_errors_sandwich[k] / res.std_errors[k] for k in res.std_errors]
    # ~20 tiles of 8 x 8 px on the object at 48 x 36: the sandwich's own sampling error
    # is tens of percent
    assert all(0.4 < q < 2.5 for q in ratio) and 0.6 < np.median(ratio) < 1.6, ratio


@pytest.mark.extensive
def test_the_sandwich_counts_correlated_errors(problem):
    sc, gb, truth, targets, start = problem
    h, w = gb.shape
    smooth = targets * (1 + 0.1 * np.sin(np.linspace(0, 3, w))[None, None, None, :])
    res2 = fit(gb, sc.lights, smooth, [0.0, 1.0], start, free=KDKSP)
    ratio2 = [res2.std_errors_sandwich[k] / res2.std_errors[k] for k in res2.std_errors]
    assert np.median(ratio2) > 2, ratio2


def _coloured(problem):
    """Targets rendered with the albedo and skin colours scaled per channel, thin fur (the
    skin shows); the start with dry Kd at the truth's (the albedo factor carries that
    scale: dry Kd is not free)."""
    sc, gb, truth, _, start = problem
    a, b = np.array([0.8, 1.1, 0.9], np.float32), np.array([1.3, 0.7, 1.0], np.float32)
    skin = gb.skin if gb.skin is not None else gb.albedo
    g2 = jaxfur.GBuffer(
        gb.normal, gb.tangent, gb.view, gb.albedo * a[:, None, None], gb.mask,
        gb.wetness, skin * b[:, None, None], gb.tangent_map, gb.drying,
    )  # fmt: skip
    thin = jaxfur.WetDry(truth.dry.replace(D=0.3), truth.wet.replace(D=0.3))
    tg = np.stack([np.asarray(jaxfur.shade(g2, thin, sc.lights, fu=f)) for f in (0.0, 1.0)])
    s0 = jaxfur.WetDry(start.dry.replace(D=0.3, Kd=truth.dry.Kd), start.wet.replace(D=0.3))
    return sc, gb, tg, s0, a, b


COLOURED = ("wet.Kd", "Ks", "p", "albedo", "skin")


def test_albedo_and_skin_factors_in_closed_form(problem):
    """Variable projection (our LM) recovers the six factors with the other unknowns."""
    sc, gb, tg, s0, a, b = _coloured(problem)
    vp = fit(gb, sc.lights, tg, [0.0, 1.0], s0, free=COLOURED)
    assert vp.converged, vp.message
    assert np.allclose(vp.factors["albedo"], a, rtol=1e-4), vp.factors
    assert np.allclose(vp.factors["skin"], b, rtol=1e-4), vp.factors
    assert "albedo.r" in vp.std_errors and np.isfinite(vp.std_errors["skin.g"])


@pytest.mark.extensive
def test_bfgs_finds_the_same_factors_as_ordinary_unknowns(problem):
    sc, gb, tg, s0, a, b = _coloured(problem)
    bf = fit(gb, sc.lights, tg, [0.0, 1.0], s0, free=COLOURED, solver="bfgs", max_steps=300)
    assert np.allclose(bf.factors["albedo"], a, rtol=1e-3), bf.factors


@pytest.mark.extensive
def test_the_photo_free_set(problem):
    """The default for images the model did not make: the surface shadow, colours and
    (when Kdskin varies with wetness) the wet-skin factor are free; Kd only wet."""
    sc, gb, truth, targets, start = problem
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, target_kind="photo", max_steps=100)
    keys = set(res.std_errors)
    assert {"rho_surface", "wmin", "wmax", "albedo.r", "skin.b", "wet.Kd"} <= keys
    assert "dry.Kd" not in keys and "rho_reflect" not in keys
    assert res.loss < 1e-3 * res.history[0][1]
