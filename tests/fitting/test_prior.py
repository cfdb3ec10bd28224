"""The prior on the wet / dry ratios (``_prior``): its residuals and Jacobian by hand, and
in a fit: a split the images do not determine takes the thesis' ratios, a ratio they do
determine stays where they put it, and only our LM takes a prior."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fitting._fit import fit
from jaxfur.fitting._prior import S_MIN, Prior, PriorTerm, prior_of, prior_weight
from jaxfur.fitting._unknowns import Unknown, bounds_plan, unconstrained

P = Unknown.param


def test_residuals_and_jacobian_by_hand():
    """Only the fields with a side moved get a row; a side not moved keeps the start's
    value; ``Kd = exp(u)`` and ``Ks = exp(u)``, so ``d log(V_wet / V_dry) / du`` is ±1."""
    start = jaxfur.WetDry.default()  # dry Kd 1
    keys = [P("Kd", "wet"), P("Ks", "dry"), P("Ks", "wet")]
    plan = bounds_plan(keys, start)
    u = unconstrained({keys[0]: 0.5, keys[1]: 0.2, keys[2]: 0.3}, plan)
    u = np.array([u[k] for k in keys])
    prior = Prior(("l", "Kd", "Ks"), (1.02, 0.7, 1.3), (0.05, 0.25, 0.5))
    term = PriorTerm(prior, keys, plan, start)
    expected = [
        (math.log(0.5 / 1.0) - math.log(0.7)) / 0.25,  # Kd: -30 %, sigma 0.25
        (math.log(0.3 / 0.2) - math.log(1.3)) / 0.5,  # Ks: +30 %, sigma 0.5
    ]
    np.testing.assert_allclose(term.residual(u), expected, rtol=1e-12)
    G, half = term.gram(u)
    J = np.array([[4.0, 0.0, 0.0], [0.0, -2.0, 2.0]])  # 1 / sigma
    A = np.concatenate([J, np.array(expected)[:, None]], axis=1)
    np.testing.assert_allclose(G, A.T @ A, rtol=1e-8, atol=1e-8)
    assert half == pytest.approx(0.5 * sum(e * e for e in expected), rel=1e-12)
    # nothing moved that the prior reads: no rows, and the term is falsy
    assert not PriorTerm(Prior.thesis(), [P("D")], bounds_plan([P("D")], start), start)


def test_the_jacobian_reads_every_unknown_a_ratio_depends_on():
    """Against central differences over every moved unknown (the ordered fields' bounds
    read each other: ``rt`` and ``l`` come after ``rb``): the columns ``gram`` leaves out
    are those of the unknowns no ratio depends on."""
    start = jaxfur.preset("tiger")
    keys = [P(f, s) for f in ("l", "rb", "Kd", "p") for s in ("dry", "wet")] + [P("rt"), P("D")]
    plan = bounds_plan(keys, start)
    values = {k: float(getattr(getattr(start, k.side or "dry"), k.field)) for k in keys}
    values[P("l", "wet")], values[P("rb", "wet")] = 2.7, 0.33
    u0 = unconstrained(values, plan)
    u = np.array([u0[k] for k in keys])
    term = PriorTerm(Prior.thesis(), keys, plan, start)
    G, _ = term.gram(u)
    h = 1e-5
    J = np.stack(
        [(term.residual(u + h * e) - term.residual(u - h * e)) / (2 * h) for e in np.eye(len(u))],
        axis=1,
    )
    assert np.abs(J[:, -2:]).max() == 0  # rt and D: no ratio reads them
    np.testing.assert_allclose(G[:-1, :-1], J.T @ J, rtol=1e-6, atol=1e-9)


def test_a_prior_on_the_length_alone_reads_the_radius_too():
    """``l = rb (1 + exp(u))``: the length's ratio moves with the radius's unknowns."""
    start = jaxfur.preset("tiger")
    keys = [P(f, s) for f in ("l", "rb") for s in ("dry", "wet")]
    plan = bounds_plan(keys, start)
    u0 = unconstrained({k: float(getattr(getattr(start, k.side), k.field)) for k in keys}, plan)
    u = np.array([u0[k] for k in keys])
    term = PriorTerm(Prior(("l",), (1.02,), (0.05,)), keys, plan, start)
    h = 1e-5
    J = np.stack(
        [(term.residual(u + h * e) - term.residual(u - h * e)) / (2 * h) for e in np.eye(4)],
        axis=1,
    )
    assert np.abs(J[:, 2:]).max() > 1  # the radius's columns are not zero ...
    np.testing.assert_allclose(term.gram(u)[0][:-1, :-1], J.T @ J, rtol=1e-6)  # ... and read


@pytest.mark.parametrize(
    "args, match",
    [
        ((("D",), (1.0,), (0.1,)), "does not vary with wetness"),
        ((("Kd",), (0.0,), (0.1,)), "expected finite and > 0"),
        ((("Kd",), (0.7,), (math.inf,)), "expected finite and > 0"),
        ((("Kd", "l"), (0.7,), (0.1,)), "one of each per field"),
    ],
)
def test_a_bad_prior_is_refused(args, match):
    with pytest.raises(ValueError, match=match):
        Prior(*args)


def test_the_thesis_prior():
    """Table 4.2's ratios of the length, the radius and the diffuse (SPEC 1)."""
    p = Prior.thesis()
    assert dict(zip(p.fields, p.ratios)) == {"l": 1.02, "rb": 1.2, "Kd": 0.7}
    assert all(s > 0 for s in p.sigmas)


def test_the_weight_is_the_images_mean_square_with_a_floor():
    assert prior_weight(3.0, 100) == pytest.approx(0.06)
    assert prior_weight(0.0, 100) == S_MIN**2


@pytest.mark.parametrize(
    "prior, target_kind, solver, expected",
    [
        (None, "photo", "lm", "thesis"),
        (None, "render", "lm", None),
        (None, "photo", "bfgs", None),
        ("none", "photo", "lm", None),
        ("thesis", "render", "lm", "thesis"),
    ],
)
def test_the_default_prior(prior, target_kind, solver, expected):
    got = prior_of(prior, target_kind, solver)
    assert (got is None) if expected is None else (got == Prior.thesis())


@pytest.mark.parametrize(
    "prior, solver, match",
    [("thesis", "bfgs", "only our Levenberg"), ("flat", "lm", "choose one of")],
)
def test_bad_priors_are_refused(prior, solver, match):
    with pytest.raises(ValueError, match=match):
        prior_of(prior, "photo", solver)


@pytest.fixture(scope="module")
def noisy_tiger(tiger_fit_problem):
    """The tiger dry and soaked with wet Kd at 0.9 of dry (the thesis says 0.7), and
    Gaussian noise of 0.01: a target the model meets up to noise."""
    sc, gb, truth, _ = tiger_fit_problem
    truth = dataclasses.replace(truth, wet=dataclasses.replace(truth.wet, Kd=0.9))
    clean = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=f) for f in (0.0, 1.0)])
    rng = np.random.default_rng(7)
    noisy = np.asarray(clean) + rng.normal(0.0, 0.01, clean.shape).astype(np.float32)
    return sc, gb, truth, jnp.asarray(noisy)


def test_an_undetermined_split_takes_the_thesis_ratios(noisy_tiger):
    """``l`` and ``rb`` enter only through the coverage ``D·A_h`` of each side: the images
    fix the coverage's wet / dry ratio, not how length and radius share it. With the
    prior the split is the thesis' (l +2 %, rb +20 %: the truth's, so the coverage ratio
    agrees), and ``wet.Kd``, which the images determine, stays at the truth's 0.9, not the
    prior's 0.7. Without it the split is wherever the solver ended."""
    sc, gb, truth, targets = noisy_tiger
    dry = truth.dry  # the start: the truth with the wet l, rb and Kd at their dry values
    start = dataclasses.replace(
        truth, wet=dataclasses.replace(truth.wet, l=dry.l, rb=dry.rb, Kd=dry.Kd)
    )
    free = ("dry.l", "wet.l", "dry.rb", "wet.rb", "wet.Kd")
    kw = dict(free=free, space="linear", loss="l2")
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, prior="thesis", **kw)
    q = res.options["prior"]["ratios"]
    # promised: within a tenth of the thesis' sigma (0.05 and 0.10 in log); regression
    # bounds beside (measured 1e-4 and 3e-4)
    assert abs(math.log(q["l"] / 1.02)) < 0.005 and abs(math.log(q["l"] / 1.02)) < 1e-3, q
    assert abs(math.log(q["rb"] / 1.2)) < 0.01 and abs(math.log(q["rb"] / 1.2)) < 2e-3, q
    assert 0 < res.options["prior"]["share"] < 0.01
    none = fit(gb, sc.lights, targets, [0.0, 1.0], start, prior="none", **kw)
    assert none.options["prior"] is None
    ratio = float(none.params.wet.l / none.params.dry.l)
    assert abs(math.log(ratio / 1.02)) > 0.02, ratio  # the test tells the two apart (1.12)
    # the Kd the images determine: within the noise of the truth's 0.9, and the prior pulls
    # it toward 0.7 by ~ (se / sigma)^2 of the way (measured 2e-4)
    kd = float(none.params.wet.Kd / none.params.dry.Kd)
    assert abs(q["Kd"] - 0.9) < 0.01 and 0 <= kd - q["Kd"] < 1e-3, (q, kd)
