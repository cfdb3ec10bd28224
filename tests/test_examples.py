"""Every scene file in ``examples/`` loads and renders (at a test size) on both backends."""

import dataclasses
import pathlib

import numpy as np
import pytest

from jaxfur.render import render_scene
from jaxfur.scene import load_scene

EXAMPLES = sorted((pathlib.Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))
PARITY = 1e-4  # the GLSL twin's contract (SPEC; tests/render, tests/gl)


def test_there_are_examples():
    assert EXAMPLES


@pytest.fixture(scope="module", params=EXAMPLES, ids=lambda p: p.name)
def tiny(request):
    """The example at 32x24 (its own camera otherwise); a fresh scene per example."""
    sc = load_scene(request.param)
    return dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, width=32, height=24))


def test_renders_on_both_backends(tiny):
    img = render_scene(tiny, "jax")
    assert img.shape == (3, 24, 32) and img.dtype == np.float32
    assert np.isfinite(img).all() and (img >= 0).all()
    assert (img.max(0) > 0).mean() > 0.05  # the animal is in view
    np.testing.assert_allclose(render_scene(tiny, "gl"), img, atol=PARITY)


def test_wet_dachshund_is_the_built_in_default_spelled_out():
    """Its header says so; the values must agree with ``load_scene(None)``."""
    (path,) = [p for p in EXAMPLES if p.name == "wet_dachshund.toml"]
    a, b = load_scene(path), load_scene(None)
    assert a.camera == b.camera
    assert a.fu == b.fu and a.lift == b.lift
    assert len(a.lights) == len(b.lights)
    for la, lb in zip(a.lights, b.lights):
        np.testing.assert_allclose(np.asarray(la.direction), np.asarray(lb.direction))
        np.testing.assert_allclose(np.asarray(la.color), np.asarray(lb.color))
    assert a.fur.to_dict() == b.fur.to_dict()
    np.testing.assert_array_equal(np.asarray(a.albedo), np.asarray(b.albedo))
    np.testing.assert_array_equal(np.asarray(a.mesh.positions), np.asarray(b.mesh.positions))
