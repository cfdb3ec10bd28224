"""Host-side pieces of the GL shading: the lights' unit directions."""

import jax.numpy as jnp
import numpy as np

from jaxfur import Light
from jaxfur.gl._shade import unit_directions
from jaxfur.model import _safe


def test_unit_directions_are_the_models_normalisation_in_float32():
    """The shader reads the directions as given (unit): they must be what
    ``_safe.normalize`` makes of them in float32, the (0, 0, 1) fallback of a
    direction shorter than eps included."""
    rng = np.random.default_rng(0)
    dirs = [tuple(rng.normal(size=3) * s) for s in (1e-3, 1.0, 7.0, 1e3)] + [(1e-9, 0.0, 0.0)]
    lights = [Light(d) for d in dirs]
    got = unit_directions(lights)
    assert got.dtype == np.float32 and got.shape == (5, 3)
    v = np.stack([np.asarray(light.direction, np.float32) for light in lights], axis=1)
    ref = np.array(_safe.normalize(tuple(jnp.asarray(v)), (0.0, 0.0, 1.0)), np.float64).T
    assert np.abs(got - ref).max() <= 2 * np.finfo(np.float32).eps  # a rounding or two
    assert np.array_equal(got[-1], [0, 0, 1])
    assert np.abs(np.linalg.norm(got[:-1].astype(np.float64), axis=1) - 1).max() < 3e-7
