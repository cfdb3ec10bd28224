import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fitting import fit
from jaxfur.fitting._unknowns import unknowns
from jaxfur.render import scene_gbuffer

KDKSP = ("Kd", "Ks", "p")


@pytest.fixture(scope="module")
def setup(tiger_fit_problem):
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(
        base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0)
    )
    return (*tiger_fit_problem, start)


@pytest.fixture(scope="module")
def kdksp_fit(setup):
    """Kd, Ks, p from the perturbed start: run once, read by
    several tests (FitResult holds values only; no test changes it)."""
    sc, gb, truth, targets, start = setup
    return fit(gb, sc.lights, targets, [0.0, 1.0], start, free=KDKSP)


def _value(wd, key):
    side = wd.wet if key.side == "wet" else wd.dry
    return float(getattr(side, key.field))


def test_recovers_the_tiger_preset(setup, kdksp_fit):
    sc, gb, truth, targets, start = setup
    res = kdksp_fit
    assert res.converged and res.loss < 1e-12
    for key in unknowns(KDKSP):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    assert res.history and res.history[-1][1] <= res.history[0][1]


def test_noise_is_consistent_with_the_standard_errors(setup):
    sc, gb, truth, targets, start = setup
    rng = np.random.default_rng(0)
    noisy = targets + 0.01 * rng.normal(size=targets.shape).astype(np.float32) * np.asarray(gb.mask)
    res = fit(gb, sc.lights, noisy, [0.0, 1.0], start, free=KDKSP)
    for key in res.unknowns:
        se = res.std_errors[key.name]
        assert se > 0
        assert abs(_value(res.params, key) - _value(truth, key)) <= 3 * se, key


@pytest.mark.parametrize(
    "solver",
    [
        pytest.param("gn", marks=pytest.mark.extensive),
        # BFGS runs in the default suite in test_bounds.py (it must stay in the valid set)
        pytest.param("bfgs", marks=pytest.mark.extensive),
        # a gradient solver's program of its own; BFGS's runs in test_bounds.py
        pytest.param("adam", marks=pytest.mark.extensive),
    ],
)
def test_other_solvers(setup, solver):
    sc, gb, truth, targets, start = setup
    start = jaxfur.WetDry(
        start.dry.replace(p=10.0), start.wet.replace(p=7.3)
    )  # p is not free here: the truth
    res = fit(
        gb,
        sc.lights,
        targets,
        [0.0, 1.0],
        start,
        free=("Kd", "Ks"),
        solver=solver,
        max_steps=500 if solver == "adam" else 200,
    )
    assert res.loss < 1e-8


def test_bad_input(setup):
    sc, gb, truth, targets, start = setup
    with pytest.raises(ValueError, match="targets have shape"):
        fit(gb, sc.lights, targets[:, :, :10], [0.0, 1.0], start)
    with pytest.raises(ValueError, match="NaN or Inf"):
        fit(gb, sc.lights, targets.at[0, 0, 5, 5].set(jnp.nan), [0.0, 1.0], start)
    with pytest.raises(ValueError, match="mask is empty"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, mask=jnp.zeros(gb.shape, bool))
    with pytest.raises(ValueError, match="cannot be fitted"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, free=("ni",))
    with pytest.raises(ValueError, match="unknown solver"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, solver="adamw")


def test_fitted_parameters_rendered_by_glsl_reproduce_the_targets(setup, kdksp_fit):
    """The fit's params.json feeds the GLSL renderer: its images match the targets to the
    parity bound plus the fit's own residual."""
    import dataclasses

    from jaxfur.gl import RealtimeRenderer

    sc, gb, truth, targets, start = setup
    res = kdksp_fit
    scene = dataclasses.replace(sc, fur=res.params)
    r = RealtimeRenderer(scene)
    try:
        m = np.asarray(gb.mask)
        for i, fu in enumerate((0.0, 1.0)):
            r.set_fu(fu)
            r.draw()
            d = np.abs(r.read() - np.asarray(targets[i]))[:, m]
            residual = np.abs(
                np.asarray(jaxfur.shade(gb, res.params, sc.lights, fu=fu)) - np.asarray(targets[i])
            )[:, m]
            assert d.max() <= 1e-4 + residual.max()
    finally:
        r.release()


def test_fits_the_wetness_of_a_target(setup):
    """A third photo at an unknown wetness: its fu is recovered with the parameters."""
    sc, gb, truth, targets, start = setup
    third = jaxfur.shade(gb, truth, sc.lights, fu=0.6)
    tg = jnp.concatenate([targets, third[None]])
    res = fit(
        gb,
        sc.lights,
        tg,
        [0.0, 1.0, 0.3],
        start,
        free=KDKSP,
        fit_fu=[False, False, True],
    )
    assert res.converged
    assert res.fus[:2] == [0.0, 1.0]
    assert res.fus[2] == pytest.approx(0.6, abs=1e-3)
    assert "fu[2]" in res.std_errors and res.report()["fu"][2] == pytest.approx(0.6, abs=1e-3)


def test_several_views(setup):
    """Targets seen from two cameras: one G-buffer per target."""
    import dataclasses

    sc, gb, truth, targets, start = setup
    side = dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, eye=(0.3, 1.2, 4.2)))
    gb2 = scene_gbuffer(side)
    gbs = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), gb, gb2)
    tg = jnp.stack(
        [jaxfur.shade(gb, truth, sc.lights, fu=0.0), jaxfur.shade(gb2, truth, sc.lights, fu=1.0)]
    )
    res = fit(gbs, sc.lights, tg, [0.0, 1.0], start, free=KDKSP)
    assert res.converged
    for key in unknowns(KDKSP):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    with pytest.raises(ValueError, match="2 G-buffers for 3 targets"):
        fit(gbs, sc.lights, jnp.concatenate([tg, tg[:1]]), [0.0, 1.0, 0.0], start)


@pytest.mark.extensive  # optimistix on our residual: test_problem.py, in the default suite
def test_an_optimistix_solver_instance_can_be_given(setup):
    import optimistix as optx

    sc, gb, truth, targets, start = setup
    res = fit(
        gb,
        sc.lights,
        targets,
        [0.0, 1.0],
        start,
        free=KDKSP,
        solver=optx.Dogleg(rtol=1e-6, atol=1e-8),
    )
    assert res.converged
    for key in unknowns(KDKSP):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key


@pytest.mark.extensive  # the largest fit (every default unknown, from the default start)
def test_recovers_the_default_free_set_and_names_the_combinations(setup):
    """12 unknowns from the default start (rho_reflect stays fixed: SPEC 5.1, R27): every one
    recovered, and the report names what the images fix only as a combination (l with rb,
    and D with l)."""
    from jaxfur.fitting import DEFAULT_FREE

    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], jaxfur.WetDry.default(), DEFAULT_FREE)
    assert res.converged and len(res.std_errors) == 12
    assert [k.name for k in res.unknowns] == list(res.std_errors)
    for key in res.unknowns:
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    text = " ".join(res.undetermined)
    assert "dry.l and dry.rb" in text and "wet.l and wet.rb" in text
    assert any(
        u.startswith("the combination") and "·D " in u and "·dry.l" in u for u in res.undetermined
    ), res.undetermined


@pytest.mark.extensive  # a program of its own; CIE L*a*b* fits run in the default suite as
# the CLI's photo fits (tests/cli/test_fit_factors.py: lab is their default space)
def test_fits_in_cielab(setup):
    """The loss in L*a*b* / 100: the same recovery; at the truth every residual is zero."""
    from jaxfur.fitting import image_residual
    from jaxfur.fitting._residuals import to_space

    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=KDKSP, space="lab")
    assert res.converged
    for key in unknowns(KDKSP):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    lab = to_space(targets, "lab")
    assert float(lab[:, 0].max()) <= 1.0 and float(lab[:, 0].min()) >= 0.0  # L*/100
    r = image_residual(
        gb, truth, sc.lights, lab, jnp.array([0.0, 1.0]), gb.mask.astype(jnp.float32), space="lab"
    )
    assert float(jnp.abs(r).max()) < 1e-6
    with pytest.raises(ValueError, match="unknown loss space 'xyz'"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, space="xyz")


def test_per_target_masks_and_bad_mask_shape(setup):
    """A mask per target narrows each target's pixels; a wrong-shaped mask is refused."""
    sc, gb, truth, targets, start = setup
    bad = np.asarray(targets).copy()
    bad[0, :, :, 30:] = 0.5  # the dry target is spoiled on the right, the wet one on the left
    bad[1, :, :, :10] = 0.5
    m = np.ones((2, 36, 48), bool)
    m[0, :, 30:] = False
    m[1, :, :10] = False
    res = fit(gb, sc.lights, bad, [0.0, 1.0], start, free=KDKSP, mask=m)
    assert res.converged
    for key in unknowns(KDKSP):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    with pytest.raises(ValueError, match="mask has shape \\(36, 40\\)"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, mask=np.ones((36, 40), bool))


@pytest.mark.extensive
def test_float32_lm_does_not_stop_short_on_a_degenerate_problem():
    """Regression: in float32, with the 13 default unknowns (l, rb, D only fixed as
    combinations) and a small step box, J^T J + mu I went indefinite, the Cholesky failed,
    the zero step read as converged at loss 6e-7. A fresh process without x64."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import dataclasses, jax, numpy as np
        import jaxfur
        from jaxfur.fitting import DEFAULT_FREE, fit
        from jaxfur.render import scene_gbuffer
        from jaxfur.scene import load_scene
        from jaxfur.fitting import LevenbergMarquardt
        assert not jax.config.jax_enable_x64
        sc = load_scene(None)
        sc.camera = dataclasses.replace(sc.camera, width=64, height=64)
        gb = scene_gbuffer(sc)
        truth = jaxfur.preset("tiger")
        tg = np.stack([np.asarray(jaxfur.shade(gb, truth, sc.lights, fu=f)) for f in (0.0, 1.0)])
        res = fit(gb, sc.lights, tg, [0.0, 1.0], jaxfur.WetDry.default(), DEFAULT_FREE,
                  solver=LevenbergMarquardt(max_step=0.5))
        assert res.converged and res.loss < 1e-12, (res.message, res.loss)
        print("ok")
        """
    )
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok")
