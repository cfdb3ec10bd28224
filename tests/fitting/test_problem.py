"""``FitProblem``: the one problem behind ``fit`` and ``fit_batch``, its public residual
usable by optimistix directly, typed unknowns, and errors that name the library's own
arguments."""

import dataclasses
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from test_fit_batch import _batch_problem

import jaxfur
from jaxfur.fitting import FitProblem, FreeSetError, Unknown, unknowns
from jaxfur.fitting._unknowns import bounds_plan, natural, start_values, unconstrained

FITTING = pathlib.Path(jaxfur.__file__).parent / "fitting"


@pytest.fixture(scope="module")
def ks_problem():
    """The batch test's scene (32x24, the tiger dry and soaked) as one problem: free Ks
    from the default start (the tiger differs from it in Ks only), so its programs are
    those ``fit_batch`` compiled (the session's compilation cache serves them)."""
    sc, gbs, targets, truths = _batch_problem(b=1)
    gb = jax.tree_util.tree_map(lambda x: x[0], gbs)
    start = jaxfur.WetDry.default()
    problem = FitProblem.make(gb, sc.lights, targets[0], [0.0, 1.0], start, free=("Ks",))
    return sc, gb, targets[0], truths[0], problem


def test_optimistix_solves_the_public_residual_directly(ks_problem):
    """What a user writes: optimistix's own LM on ``problem.residual`` from ``problem.y0``
    with ``problem.args`` recovers the tiger's dry and wet Ks."""
    sc, gb, targets, truth, problem = ks_problem
    sol = optx.least_squares(
        problem.residual, optx.LevenbergMarquardt(1e-8, 1e-8), problem.y0, args=problem.args
    )
    assert sol.result == optx.RESULTS.successful
    fitted = problem.params(sol.value)
    for side in ("dry", "wet"):
        got, want = float(getattr(fitted, side).Ks), float(getattr(truth, side).Ks)
        assert got == pytest.approx(want, rel=1e-3), side  # what a fit promises (as fit's tests)
        assert got == pytest.approx(want, rel=1e-6), side  # regression: measured ~1e-8
    r = problem.residual(sol.value, problem.args)
    assert r.shape == problem.shape == (2, 3, 24, 32)
    assert float(jnp.max(jnp.abs(r))) < 1e-5  # exact targets: nothing left at the solution


def test_the_residual_count_and_the_data_of_another_fit(ks_problem):
    """One residual count for every driver: all residuals for the mean square, the masked
    pixels' three channels for the standard errors; ``with_data`` keeps the structure and
    refuses data of another shape or with other maps."""
    sc, gb, targets, truth, problem = ks_problem
    assert problem.size == 2 * 3 * 24 * 32
    assert problem.n_eff == 2 * 3 * int(np.asarray(gb.mask).sum())
    assert [k.name for k in problem.moved] == ["dry.Ks", "wet.Ks"] and not problem.projected
    other = problem.with_data(gb, np.asarray(targets)[::-1], [1.0, 0.0])
    assert other.program is problem.program and list(other.fus) == [1.0, 0.0]
    with pytest.raises(ValueError, match="targets have shape"):
        problem.with_data(gb, np.asarray(targets)[:, :, :10], [0.0, 1.0])
    assert gb.wetness is not None  # the dog's rain map
    with pytest.raises(ValueError, match="the same maps are needed"):
        problem.with_data(dataclasses.replace(gb, wetness=None), targets, [0.0, 1.0])


def test_a_pooled_residual_counts_the_blocks_it_touches(ks_problem):
    """With 8 x 8 blocks the standard errors count three channels of every block some mask
    pixel is in (counted here block by block), not of every pixel."""
    sc, gb, targets, truth, problem = ks_problem
    pooled = dataclasses.replace(problem, options=dataclasses.replace(problem.options, pool=8))
    m = np.asarray(problem.masks) > 0
    blocks = sum(
        bool(m[t, y : y + 8, x : x + 8].any())
        for t in range(m.shape[0])
        for y in range(0, m.shape[1], 8)
        for x in range(0, m.shape[2], 8)
    )
    assert 0 < blocks < m.sum() and pooled.n_eff == 3 * blocks


@pytest.mark.parametrize("n_lights, want", [(None, []), (1, []), (3, [1, 2])])
def test_fill_lights_are_every_light_but_the_first(n_lights, want):
    """The first light's intensity is the scale the albedo and skin factors carry (with
    every light free, scaling all lights up and both factors and Ks down changes nothing);
    before the scene is read there are none to name."""
    keys = unknowns(("albedo", "fill_lights"), n_lights=n_lights)
    assert keys[3:] == [Unknown.light(i) for i in want]
    with pytest.raises(FreeSetError, match="given twice"):
        unknowns(("fill_lights", "light[2]"), n_lights=3)


def test_unknowns_are_typed_keys_printed_by_name():
    keys = unknowns(("Kd", "D", "wet.Ks", "albedo", "lights"), n_lights=2)
    names = ["dry.Kd", "wet.Kd", "D", "wet.Ks", "albedo.r", "albedo.g", "albedo.b"]
    assert [k.name for k in keys] == names + ["light[0]", "light[1]"]
    assert keys[0] == Unknown("param", "Kd", "dry") and keys[2] == Unknown.param("D", "wet")
    assert keys[-1] == Unknown.light(1) and keys[-1].root == "I_1" and keys[-1].index == 1
    assert Unknown.fu(2).name == "fu[2]" and Unknown.fu(2).kind == "fu"
    assert [k.kind for k in keys[4:7]] == ["albedo"] * 3 and all(k.is_linear for k in keys[4:7])
    assert keys[2].root == "dry.D"  # a shared field reads the dry side's root
    # a dict of unknowns flattens (JAX pytrees) in the order of the printed names
    leaves = jax.tree_util.tree_leaves({k: i for i, k in enumerate(keys)})
    assert [keys[i].name for i in leaves] == sorted(k.name for k in keys)


def test_bounds_keyed_by_unknowns_round_trip():
    base = jaxfur.WetDry.default()
    keys = unknowns(("l", "rb", "rt", "wmin", "wmax", "light[0]")) + [Unknown.fu(0)]
    plan = bounds_plan(keys, base)
    nat = start_values(keys, base, fus=[0.25])
    assert nat[Unknown.fu(0)] == 0.25 and nat[Unknown.light(0)] == 1.0
    back = natural(unconstrained(nat, plan), plan)
    for k in keys:
        assert back[k] == pytest.approx(nat[k], rel=1e-12), k.name


def test_free_set_errors_name_the_argument_not_a_flag():
    with pytest.raises(FreeSetError, match=r"^free: 'light\[3\]': the scene has 2 light\(s\)$"):
        unknowns(("Kd", "light[3]"), n_lights=2)
    with pytest.raises(FreeSetError, match="^free: 'ni' cannot be fitted") as e:
        unknowns(("ni",))
    assert e.value.detail.startswith("'ni' cannot be fitted")
    with pytest.raises(FreeSetError, match="^free: an unknown is given twice"):
        unknowns(("Kd", "dry.Kd"))
    # no library message of the fitting layer names a command-line flag
    flags = []
    for path in sorted(FITTING.glob("*.py")):
        flags += [f"{path.name}: {m}" for m in re.findall(r"[\"']--[a-z]", path.read_text())]
    assert not flags, flags


def test_the_two_drivers_build_the_problem():
    """``fit`` and ``fit_batch`` have no checks, counts or messages of their own: they read
    the problem's (the shared module holds the one set-up)."""
    src = {n: (FITTING / f"{n}.py").read_text() for n in ("_fit", "_batch")}
    for name, text in src.items():
        assert "FitProblem.make(" in text, name
        for own in ("def _check", "isfinite", "NamedSharding", "reached max_steps"):
            assert own not in text, (name, own)
