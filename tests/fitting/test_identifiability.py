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
