"""Residuals of several targets, views and lightings."""

import numpy as np
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.render import scene_gbuffer


@pytest.fixture(scope="module")
def setup(tiger_fit_problem):
    return (*tiger_fit_problem, jaxfur.WetDry.default())


def test_stack_views_pads_with_black_lights(setup):
    """A view with fewer lights gets colour-0 lights, which must add exactly nothing."""
    from jaxfur.fitting import stack_views

    sc, gb, truth, targets, start = setup
    one = (sc.lights[0],)
    gbs, lights = stack_views([gb, gb], [one, sc.lights])
    assert len(lights) == 2 and lights[1].color.shape == (2, 3)
    padded = (
        lights[0].__class__(lights[0].direction[0], lights[0].color[0]),
        lights[1].__class__(lights[1].direction[0], lights[1].color[0]),
    )
    np.testing.assert_array_equal(
        np.asarray(jaxfur.shade(gb, truth, padded, fu=0.3)),
        np.asarray(jaxfur.shade(gb, truth, one, fu=0.3)),
    )
    with pytest.raises(ValueError, match="views must have one size"):
        stack_views([gb, scene_gbuffer(small_default_scene(20, 10))], [one, one])
