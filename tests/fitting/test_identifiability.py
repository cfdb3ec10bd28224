"""What the images determine: pairs and combinations the report must name."""

import jax.numpy as jnp
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.fitting import fit
from jaxfur.render import scene_gbuffer


@pytest.fixture(scope="module")
def setup(tiger_fit_problem):
    return (*tiger_fit_problem, jaxfur.WetDry.default())


@pytest.mark.extensive  # the default suite keeps the combination test below
def test_reports_what_the_images_do_not_determine(setup):
    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, max_steps=30)
    text = " ".join(res.undetermined)
    assert "dry.l and dry.rb" in text  # l and rb enter only through A_h = l (rb + rt) / 2


def test_names_a_combination_of_several_unknowns_the_images_do_not_determine():
    """Fur radiance scales with Kd and Ks times the rho blend: scaling (Kd, Ks) up and both
    rho down leaves every image unchanged, a null direction of four unknowns, which no
    pairwise correlation shows; the report must name it."""
    sc = small_default_scene(48, 36)
    gb = scene_gbuffer(sc)
    truth = jaxfur.preset("dalmatian")  # rho_reflect = rho_transmit = 0.5: inside their range
    targets = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=f) for f in (0.0, 1.0)])
    res = fit(
        gb,
        sc.lights,
        targets,
        [0.0, 1.0],
        truth,
        free=("Kd", "Ks", "rho_reflect", "rho_transmit"),
        max_steps=20,
    )
    combos = [u for u in res.undetermined if u.startswith("the combination")]
    assert combos, res.undetermined
    for name in ("dry.Kd", "wet.Kd", "rho_reflect", "rho_transmit"):
        assert name in combos[0], combos[0]


def test_a_variance_left_below_zero_by_rounding_is_no_standard_error_of_zero():
    """JᵀJ indefinite by rounding along a direction an unknown is only partly in (weight
    0.05 < the 0.1 that names it undetermined): the pseudo-inverse's variance for it is
    negative (0.9975 - 2.5e6, by hand), and its standard error is infinite, not 0."""
    import numpy as np

    from jaxfur.fitting._identifiability import identify

    s = 0.05
    c = np.sqrt(1 - s * s)
    V = np.array([[c, -s], [s, c]])  # columns: eigenvectors, the second the null one
    JTJ = V @ np.diag([1.0, -1e-9]) @ V.T
    assert np.linalg.pinv(JTJ, rcond=1e-10)[0, 0] < 0  # the case itself
    se, _, _, se_sw = identify(JTJ, 2.0, 4, ["a", "b"], np.eye(2), meat=np.eye(2))
    assert se["a"] == np.inf and se["b"] == np.inf
    assert se_sw["a"] == np.inf and se_sw["b"] == np.inf
    # a well-posed JᵀJ keeps its finite errors: sigma² (JᵀJ)⁻¹, sigma² = 2 / (4 - 2)
    se, _, _, _ = identify(np.diag([4.0, 1.0]), 2.0, 4, ["a", "b"], np.eye(2))
    assert se == {"a": pytest.approx(0.5, rel=1e-12), "b": pytest.approx(1.0, rel=1e-12)}
