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
    """A view with fewer lights gets colour-0 lights, which must add nothing: their terms
    are exact zeros, but the two-light program is another program than the one-light one,
    and its codegen may contract the other sums differently (seen with LLVM's optimisations
    off: 1.5 ulp), so the images agree to float32 rounding, not bit for bit."""
    from jaxfur.fitting import stack_views

    sc, gb, truth, targets, start = setup
    one = (sc.lights[0],)
    gbs, lights = stack_views([gb, gb], [one, sc.lights])
    assert len(lights) == 2 and lights[1].color.shape == (2, 3)
    padded = (
        lights[0].__class__(lights[0].direction[0], lights[0].color[0]),
        lights[1].__class__(lights[1].direction[0], lights[1].color[0]),
    )
    got = np.asarray(jaxfur.shade(gb, truth, padded, fu=0.3))
    want = np.asarray(jaxfur.shade(gb, truth, one, fu=0.3))
    assert got.dtype == want.dtype == np.float32
    eps = np.finfo(np.float32).eps
    assert np.all(np.abs(got - want) <= 4 * eps * np.abs(want))  # promised: rounding only
    assert np.all(np.abs(got - want) <= 2 * eps * np.abs(want))  # regression: 1.5 ulp seen
    with pytest.raises(ValueError, match="views must have one size"):
        stack_views([gb, scene_gbuffer(small_default_scene(20, 10))], [one, one])
