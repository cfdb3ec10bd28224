"""Our host-driven LM (``_run_lm.run_lm``): the normal equations, sandwich sums and loss it
reports for the solution are those of a pass made afresh there (it keeps the accepted
point's own pass instead of making one more at the end), whether the last step was
accepted or rejected."""

import jax
import jax.numpy as jnp
import numpy as np
from test_overlap import _problem

from jaxfur.fitting import _lm
from jaxfur.fitting._run_lm import run_lm


def _check_against_a_fresh_pass(p, run):
    prog = p.program
    state, fus, delta = p.args
    y = {k: jnp.asarray(run.y[k], prog.acc) for k in prog.keys_nl}
    lin = {k: jnp.asarray(run.lin[k], prog.acc) for k in prog.keys_lin}
    fresh = jax.device_get(prog.normal_equations(y, lin, state, prog.zeros_r(), fus, delta, True))
    assert np.array_equal(run.gram, np.asarray(fresh["G"], np.float64))
    assert np.array_equal(run.meat, np.asarray(fresh["meat"], np.float64))
    assert run.f == float(fresh["f"])
    assert np.array_equal(np.asarray(run.r), np.asarray(fresh["r"]))


def test_the_solution_s_normal_equations_are_a_fresh_pass_there(tiger_fit_problem):
    p = _problem(tiger_fit_problem)
    full = run_lm(_lm.Settings(), p, max_steps=100)
    assert full.converged
    _check_against_a_fresh_pass(p, full)
    # a run stopped by the step limit right after a rejected step (its loss unchanged)
    losses = [v for _, v in full.history]
    rejected = [i for i in range(2, len(losses)) if losses[i] == losses[i - 1]]
    assert rejected, losses  # this problem has some
    cut = run_lm(_lm.Settings(), p, max_steps=rejected[0])
    assert cut.steps == rejected[0] and not cut.converged
    _check_against_a_fresh_pass(p, cut)
