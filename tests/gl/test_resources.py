"""GL objects release what they make, work as context managers, take a ``ctx``, and leave
the caller's scene alone (issue 8, item 4)."""

import dataclasses
import os

import numpy as np
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.gl import GBufferPass, GLShader, RealtimeRenderer, gl_context, shade_gl


def _rss_mb() -> float:
    """Resident set size of this process (second field of /proc/self/statm, in pages)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.fixture(scope="module")
def sphere128():
    return jaxfur.analytic_scene("sphere", 128)


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc")
def test_shade_gl_does_not_leak(sphere128):
    """60 calls at 128^2: one leaked float32 RGBA target per call would be 60 x 256 KiB
    = 15 MiB (+18 MB measured before the fix); the bound is 6 MB, the measurement ~0.6 MB."""
    gb, lights = sphere128
    p = jaxfur.FurParams()
    for _ in range(5):  # driver caches, compiled program, allocator high-water mark
        shade_gl(gb, p, lights)
    before = _rss_mb()
    for _ in range(60):
        shade_gl(gb, p, lights)
    assert _rss_mb() - before <= 6.0


def _released(obj) -> bool:
    # moderngl 5.x: release() swaps the object's native handle for an InvalidObject
    return type(obj.mglo).__name__ == "InvalidObject"


def test_glshader_is_a_context_manager_that_releases(sphere128):
    gb, lights = sphere128
    with GLShader(gb, jaxfur.FurParams(), lights) as s:
        img = s.render()
        objs = [s.prog, s.target, s.fbo, s.vao, *(t for _, t in s.textures)]
        assert not any(_released(o) for o in objs)
    assert img.shape == (3, 128, 128)
    assert all(_released(o) for o in objs)
    s.release()  # twice is harmless


def test_a_failed_glshader_leaves_nothing_behind(sphere128):
    """Per-pixel parameters are refused after the textures exist: those are released."""
    gb, lights = sphere128
    ctx = gl_context()
    made = []
    real_texture = ctx.texture

    def texture(*a, **k):
        made.append(real_texture(*a, **k))
        return made[-1]

    ctx.texture = texture
    try:
        with pytest.raises(ValueError, match="uniform parameters"):
            GLShader(gb, jaxfur.FurParams(Ks=np.full((128, 128), 0.2)), lights)
    finally:
        del ctx.texture
    assert made and all(_released(t) for t in made)


def test_gl_objects_take_a_context():
    ctx = gl_context()
    gb, lights = jaxfur.analytic_scene("sphere", 8)
    with GLShader(gb, jaxfur.FurParams(), lights, ctx=ctx) as s:
        assert s.ctx is ctx
    sc = small_default_scene(16, 12)
    with GBufferPass(sc.mesh, sc.camera, sc.albedo, ctx=ctx) as gp:
        assert gp.ctx is ctx
        gp.draw()
        assert gp.read().mask.any()
    assert all(_released(t) for t in gp.targets) and _released(gp.vbo)
    with RealtimeRenderer(sc, ctx=ctx) as r:
        assert r.ctx is ctx and r.gpass.ctx is ctx
        r.draw()
        assert np.isfinite(r.read()).all()
    assert _released(r.shade_prog) and _released(r.out) and _released(r.gpass.fbo)


def test_realtime_renderer_leaves_the_callers_scene_alone():
    sc = small_default_scene(16, 12)
    fur, fu = sc.fur, sc.fu
    copy = dataclasses.replace(sc)
    with RealtimeRenderer(sc) as r:
        r.set_fur(jaxfur.preset("tiger"), 0.8)
        assert r.scene.fur is not fur
        r.draw()
    assert sc.fur is fur and sc.fu == fu
    assert all(getattr(sc, f.name) is getattr(copy, f.name) for f in dataclasses.fields(sc))
