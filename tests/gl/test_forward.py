"""The forward GL path (one shading pass over the mesh) against the G-buffer path and JAX.

Both GL paths rasterise the same triangles with the same vertex stage (``invariant
gl_Position``) at the same sample positions, and ``forward.frag`` computes each surface
quantity with ``gbuffer.frag``'s expression; the G-buffer targets are float32, so nothing is
rounded between the passes. So the comparison is over every sample, silhouette included
(nothing is excluded), and uncovered samples must be zero in both.
"""

import dataclasses

import numpy as np
import pytest
import trimesh
from conftest import small_default_scene

import jaxfur
from jaxfur import Light
from jaxfur.gl import ForwardRenderer, RealtimeRenderer, gl_context
from jaxfur.scene import Camera, Mesh

BOUND = 1e-4  # the contract: max abs difference of the two GL paths on covered samples
# Regression bound beside it: measured 0 (bit-identical on llvmpipe) over this file.
REGRESSION = 1e-6


def _both(scene, fu, **kw):
    """Samples of both paths, and the coverage of the G-buffer pass."""
    with ForwardRenderer(scene, **kw) as f, RealtimeRenderer(scene, **kw) as g:
        f.set_fu(fu)
        g.set_fu(fu)
        f.draw()
        g.draw()
        gb = g.gpass.read()
        return f.read_samples(), g.read_samples(), np.asarray(gb.mask), gb, f.read(), g.read()


def _check(a, b, mask):
    assert a.shape == b.shape and np.isfinite(a).all()
    assert mask.sum() > 0.1 * mask.size  # a real image, not an empty frame
    err = np.abs(a - b)[:, mask].max()
    assert err <= BOUND, f"{err:.3g} breaks the contract {BOUND:g}"
    assert err <= REGRESSION, f"{err:.3g}: within the contract, over the regression bound"
    assert np.all(a[:, ~mask] == 0) and np.all(b[:, ~mask] == 0)  # background untouched


@pytest.fixture(scope="module")
def dog():
    return small_default_scene(48, 36)


@pytest.mark.parametrize(
    ("fu", "drying", "ssaa"), [(0.0, False, 1), (0.6, True, 1), (1.0, False, 2)]
)
def test_default_dog_matches_the_gbuffer_path(dog, fu, drying, ssaa):
    """The built-in dog (albedo, wetness and tangent maps) wetting, drying and with SSAA."""
    a, b, mask, _, ra, rb = _both(dog, fu, drying=drying, ssaa=ssaa)
    _check(a, b, mask)
    assert np.abs(ra - rb).max() <= REGRESSION  # the resolved images too


def test_forward_path_matches_jax_on_the_gbuffer(dog):
    """Independently of the G-buffer shading pass: JAX shading the read-back G-buffer."""
    a, _, mask, gb, _, _ = _both(dog, 0.5)
    ref = np.asarray(jaxfur.shade(gb, dog.fur, dog.lights, fu=0.5), np.float64)
    err = np.abs(a - ref)[:, mask].max()
    assert err <= BOUND
    assert err <= 2e-6  # the parity file's regression bound (test_glsl_parity.py)


@pytest.fixture(scope="module")
def ball():
    """A coarse closed icosphere, plain colour, per-vertex wetness and drying maps."""
    s = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(s.vertices, np.float32)
    mesh = Mesh(
        v, v / np.linalg.norm(v, axis=1, keepdims=True), None, np.asarray(s.faces, np.uint32)
    ).with_comb((0.0, -1.0, 0.0))
    cam = Camera((0.0, 0.3, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0, 40, 40)
    rng = np.random.default_rng(3)
    return jaxfur.Scene(
        mesh=mesh, camera=cam, lights=(Light((0.3, 0.8, 0.6)), Light((-0.5, 0.2, 0.8))),
        fur=jaxfur.preset("tiger"), fu=0.4, albedo=np.asarray((0.5, 0.3, 0.1), np.float32),
        wetness_map=rng.uniform(0, 1, len(v)).astype(np.float32),
        drying_map=rng.uniform(0, 1, len(v)).astype(np.float32),
    )  # fmt: skip


@pytest.mark.parametrize("two_sided", [False, True])
def test_ball_with_per_vertex_maps_one_and_two_sided(ball, two_sided):
    a, b, mask, _, _, _ = _both(dataclasses.replace(ball, two_sided=two_sided), 0.4, drying=True)
    _check(a, b, mask)


def test_without_the_depth_prepass_the_image_is_the_same(dog):
    """The pre-pass only skips shading hidden fragments: the nearest one wins either way."""
    with ForwardRenderer(dog) as f, ForwardRenderer(dog, prepass=False) as g:
        f.draw()
        g.draw()
        assert np.abs(f.read() - g.read()).max() <= REGRESSION


def test_takes_a_context_releases_and_refuses_another_size(dog):
    ctx = gl_context()
    with ForwardRenderer(dog, ctx=ctx) as f:
        assert f.ctx is ctx
        with pytest.raises(ValueError, match="image size"):
            f.draw(dataclasses.replace(dog.camera, width=10))
        owned = list(f._owned)
    assert owned and not f._owned  # all released on leaving the block
    f.release()  # twice is safe
    with pytest.raises(ValueError, match="ssaa"):
        ForwardRenderer(dog, ssaa=3)
