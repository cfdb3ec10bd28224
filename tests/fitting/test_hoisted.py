"""Fits with the data as arguments and the fixed part hoisted (issue 10.1): the split of
the shading (``model._split``) computes ``shade`` exactly for every free set, the compiled
programs hold no image, their size does not depend on the image's, and what is kept
between steps is pruned and reported."""

import math
import os
import re
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur import WetDry
from jaxfur.fitting._program import Options, Program
from jaxfur.fitting._unknowns import bounds_plan, start_values, unconstrained, unknowns
from jaxfur.model import Features
from jaxfur.model._split import ShadingSplit, root_values
from jaxfur.render import scene_gbuffer

# each its own compiled programs; the default suite keeps none and the widest set (the
# lobes' fields, a light's intensity is in the light-axis test below), the others behind
# --extensive (the suite's time): fits that free Kd (test_fit.py), the coverage fields
# (test_bounds.py), the rho's (test_bounds.py, test_overlap.py's photo default) and the
# wetness (test_fit.py) run through the split in the default suite
_EXT = pytest.mark.extensive
FREE_SETS = [
    (),
    pytest.param(("dry.Kd", "wet.Kd"), marks=_EXT),
    pytest.param(("dry.l", "wet.l", "dry.D", "dry.rt"), marks=_EXT),
    pytest.param(
        ("dry.rho_reflect", "dry.rho_transmit", "dry.rho_surface", "dry.wmin", "dry.wmax"),
        marks=_EXT,
    ),
    pytest.param(("dry.s", "dry.Kdskin", "wet.p", "I_1"), marks=_EXT),
    pytest.param(("fu", "dry.Ks"), marks=_EXT),
    # and the second lobe's own base, and its facet factor (R34)
    # and the surface shadow's shift with the view (R36)
    ("dry.tint", "dry.shift", "wet.Ks", "dry.Ks2", "wet.q2", "dry.qK", "dry.wview"),
]


@pytest.mark.parametrize("free", FREE_SETS, ids=lambda f: ",".join(f) or "none")
def test_prepare_then_finish_is_shade(sphere64, free):
    """H + Q + S of the split, for two wetness levels, is ``shade`` (float64, sphere with a
    wetness map and a tangent map: every term of the model is on)."""
    gb, lights = sphere64.gbuffer, sphere64.lights
    wd = jaxfur.preset("dalmatian")
    # a coloured lobe (R29), a tilted one (R30), the second lobe (R32)
    kw = {"tint": 0.4, "shift": -0.3, "Ks2": 0.3, "p2": 25.0, "qK": 1.5, "wview": 0.4}
    wd = WetDry(wd.dry.replace(**kw), wd.wet.replace(**kw, q2=6.0))  # R34 wet
    f = Features.of(gb, wd, len(lights)).general()
    dirs = jnp.stack([li.direction for li in lights])
    cols = jnp.stack([li.color for li in lights])
    roots = root_values(gb, dirs, cols, wd, fu=0.3)
    split = ShadingSplit.make(f, free, {"fu"}, roots)
    fus = jnp.array([0.3, 0.9])
    view = {k: v for k, v in roots.items() if k not in free and k != "fu"}
    vf, tf = jax.jit(lambda v, t: split.prepare(v, t, 2))(view, {} if "fu" in free else {"fu": fus})
    out = jax.jit(lambda v, t, fv, ft: split.finish(v, t, fv, ft, 2))(
        vf, tf, {k: roots[k] for k in free if k != "fu"}, {"fu": fus} if "fu" in free else {}
    )
    total = out["H"] + out["Q"] + out.get("S", 0)
    ref = jnp.stack([jaxfur.shade(gb, wd, lights, fu=x) for x in fus])
    m = np.asarray(gb.mask)
    assert np.max(np.abs(np.asarray(total - ref)[:, :, m])) <= 1e-13
    # nothing free is stored, and the frame is not stored (only what reads it), but for a
    # free shift: the lobe's tangent T_s tilts T toward N at every step (R30)
    frame = {"frame"} | (set() if "dry.shift" in free else {"N", "T", "E"})  # R30
    assert not set(split.frontier) & (set(free) | frame)


# three lights with cast shadows (the split's visibility root on the light axis); without
# them the split of several lights is test_prepare_then_finish_is_shade's (two lights)
# one light without cast shadows: --extensive (programs of their own; three with cast
# shadows hold the one-light case's terms)
@pytest.mark.parametrize(("n_lights", "cast"), [pytest.param(1, False, marks=_EXT), (3, True)])
def test_the_light_axis_holds_any_number_of_lights(sphere64, n_lights, cast):
    """One light, or three (one grazing, one behind): the split's light axis (prepare on
    the axis, a step per light) is ``shade`` with those lights, for a free set that
    recomputes per-light terms (the lobe and a light's intensity factor); with cast
    shadows (``GBuffer.visibility``, partial values) too."""
    import dataclasses

    from jaxfur.model import Light

    gb = sphere64.gbuffer
    lights = list(sphere64.lights[:1])
    if n_lights == 3:
        lights += [sphere64.lights[1], Light((1.0, 0.0, 0.05), (0.2, 0.3, 0.4))]
    if cast:
        vis = np.random.default_rng(3).uniform(0, 1, (n_lights, *gb.shape))
        vis[:, ::4] = 0.0
        gb = dataclasses.replace(gb, visibility=jnp.asarray(vis))
    wd = jaxfur.preset("dalmatian")
    f = Features.of(gb, wd, len(lights)).general()
    free = ("dry.p", "wet.Ks", f"I_{n_lights - 1}")
    if cast:  # and the second lobe (R32) without a shift: it shares the first lobe's base
        kw = {"Ks2": 0.4, "p2": 30.0}
        wd = WetDry(wd.dry.replace(**kw), wd.wet.replace(**kw))
        f = dataclasses.replace(f, shift=False)  # the dalmatian's shift is 0: exact
        free += ("dry.p2",)
    dirs = jnp.stack([li.direction for li in lights])
    cols = jnp.stack([li.color for li in lights])
    roots = root_values(gb, dirs, cols, wd, fu=0.4)
    assert ("visibility" in roots) == cast == f.cast_shadow
    split = ShadingSplit.make(f, free, {"fu"}, roots)
    view = {k: v for k, v in roots.items() if k not in free and k != "fu"}
    fus = jnp.array([0.4])
    vf, tf = jax.jit(lambda v, t: split.prepare(v, t, 1))(view, {"fu": fus})
    out = jax.jit(lambda v, t, fv: split.finish(v, t, fv, {}, 1))(
        vf, tf, {k: roots[k] for k in free}
    )
    total = out["H"] + out["Q"] + out.get("S", 0)
    ref = jaxfur.shade(gb, wd, lights, fu=0.4)[None]
    m = np.asarray(gb.mask)
    assert np.max(np.abs(np.asarray(total - ref)[:, :, m])) <= 1e-13
    if cast:  # on the light axis as well (the visibility is one of its origins)
        out = jax.jit(lambda v, t, fv: split.finish(v, t, fv, {}, 1, per_light=False))(
            vf, tf, {k: roots[k] for k in free}
        )
        total = out["H"] + out["Q"] + out.get("S", 0)
        assert np.max(np.abs(np.asarray(total - ref)[:, :, m])) <= 1e-13


def test_what_is_stored_for_kd_alone():
    """Free Kd: the diffuse term needs only its per-light weight (one node with a light
    axis, ``(2, h, w)``); the skin and specular terms are fixed images (per target: they
    depend on the wetness)."""
    sc = small_default_scene(48, 36)
    gb = scene_gbuffer(sc)
    start = jaxfur.WetDry.default()
    dirs = jnp.stack([li.direction for li in sc.lights])
    cols = jnp.stack([li.color for li in sc.lights])
    roots = root_values(gb, dirs, cols, start, 0.0)
    f = Features.of(gb, start, 2)
    split = ShadingSplit.make(f, {"dry.Kd", "wet.Kd"}, {"fu"}, roots)
    assert set(split.frontier) == {"col", "dsin", "fu_local", "albedo", "Q", "S"}
    rep = split.report()
    plane = 48 * 36 * 4
    assert rep["bytes_per_view"] <= 3 * plane + 64  # the albedo (the colours are 6 numbers)
    # two weights, two colour images and the local wetness (the dog has a rain map)
    assert rep["bytes_per_target"] <= 9 * plane + 64


def _programs(w, h):
    sc = small_default_scene(w, h)
    gb = scene_gbuffer(sc)
    start = jaxfur.WetDry.default()
    keys = unknowns(("Kd", "Ks", "p", "D"))
    plan = bounds_plan(keys, start)
    u = {k: jnp.asarray(v) for k, v in unconstrained(start_values(keys, start), plan).items()}
    prog = Program(gb, sc.lights, 2, start, keys, [], plan, [False, False], Options())
    tg = np.zeros((2, 3, h, w), np.float32)
    m = np.ones((2, h, w), np.float32)
    prep_args = (prog.view_data, prog.target_data, jnp.zeros(2), jnp.asarray(tg), jnp.asarray(m))
    prep = jax.jit(prog._prepare).lower(*prep_args).as_text()
    # the state's shapes and dtypes are all the step's lowering needs: prepare is not run
    # (nor compiled) here; its arguments as Program.prepare passes them
    dt = prog.dt
    state = jax.eval_shape(
        prog._prepare, prog.view_data, prog.target_data, jnp.zeros(2, dt), jnp.asarray(tg, dt),
        jnp.asarray(m, dt),
    )  # fmt: skip
    r0 = prog.zeros_r()
    one = jnp.ones((), prog.acc)
    step = jax.jit(prog._pass).lower(u, {}, state, r0, jnp.zeros(2), one, False).as_text()
    return prep, step


def _largest_constant(text: str) -> int:
    """Elements of the largest dense constant in a StableHLO module."""
    big = 1
    for shape in re.findall(r"stablehlo\.constant dense<.*?> : tensor<([0-9x]+)x?[a-z]", text):
        dims = [int(d) for d in shape.split("x") if d]
        big = max(big, math.prod(dims))
    return big


def test_the_programs_hold_no_image_and_do_not_grow_with_it():
    """No constant bigger than a light table in the prepare or step program, and the same
    program text (op for op) at 24x18 and 48x36: the image is an argument, so its size
    changes only the shapes, and compile time does not grow with it."""
    small, large = _programs(24, 18), _programs(48, 36)
    for text in small + large:
        assert _largest_constant(text) <= 64
    for a, b in zip(small, large):
        strip = lambda t: re.sub(r"tensor<[0-9x]*", "tensor<", t)  # noqa: E731
        assert len(a.splitlines()) == len(b.splitlines())
        assert strip(a).count("stablehlo.") == strip(b).count("stablehlo.")


def test_fit_reports_its_memory(tiger_fit_problem):
    sc, gb, truth, targets = tiger_fit_problem
    res = jaxfur.fit(gb, sc.lights, targets, [0.0, 1.0], truth, free=("Kd",), max_steps=3)
    mem = res.memory
    assert mem["total"] == sum(v for k, v in mem.items() if isinstance(v, int) and k != "total")
    assert mem["targets"] == 2 * 3 * 40 * 48 * 4  # padded to whole blocks of 8 rows
    assert "dsin" in mem["stored_nodes"] and res.report()["memory_bytes"] == mem


@pytest.mark.extensive
def test_the_second_fit_of_a_kind_compiles_nothing(tmp_path):
    """Two fresh processes, the same kind of fit (same size and free set, other targets and
    start): with the persistent compilation cache on, the second writes no new entry."""
    code = textwrap.dedent(
        """
        import dataclasses, json, sys
        import jax, numpy as np
        jax.config.update("jax_compilation_cache_dir", sys.argv[1])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        import jaxfur
        from jaxfur.render import scene_gbuffer
        from jaxfur.scene import load_scene
        sc = load_scene(None)
        sc.camera = dataclasses.replace(sc.camera, width=48, height=36)
        gb = scene_gbuffer(sc)
        truth = jaxfur.preset(sys.argv[2])
        tg = np.stack([np.asarray(jaxfur.shade(gb, truth, sc.lights, fu=f)) for f in (0.0, 1.0)])
        res = jaxfur.fit(gb, sc.lights, tg, [0.0, 1.0], jaxfur.WetDry.default(),
                         free=("Kd", "Ks", "p"), max_steps=5)
        print(json.dumps({"compile": res.compile_s}))
        """
    )
    cache = tmp_path / "xla"
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}

    def run(preset):
        r = subprocess.run([sys.executable, "-c", code, str(cache), preset], env=env, cwd=root,
                           capture_output=True, text=True, timeout=600)  # fmt: skip
        assert r.returncode == 0, r.stderr[-3000:]
        return sorted(os.listdir(cache))

    first = run("tiger")
    second = run("dog")
    assert first and second == first, set(second) - set(first)
