"""``run_steps`` drives a solver one compiled step at a time: same answer as optimistix's
own loop, a progress call and a history entry per step, honest results."""

import jax.numpy as jnp
import optimistix as optx
import pytest
from test_solvers import exp_decay, exp_problem, rosenbrock

from jaxfur.fitting import run_steps
from jaxfur.fitting._solvers import solver

Y0 = {"a": jnp.array(-1.2), "b": jnp.array(1.0)}


# lm-qr and gn with --extensive (programs of their own; the suite's time): lm and bfgs are
# the fit's two solvers, and lm-qr's linear solve is test_solvers.py's
@pytest.mark.parametrize(
    "name",
    ["lm", pytest.param("lm-qr", marks=pytest.mark.extensive), "bfgs"]
    + [pytest.param("gn", marks=pytest.mark.extensive)],
)
def test_same_iterates_as_optimistix(name):
    s = solver(name)
    ref = optx.least_squares(rosenbrock, s, Y0, max_steps=300, throw=False)
    run = run_steps(s, rosenbrock, Y0, None, max_steps=300)
    assert run.result == optx.RESULTS.successful
    assert run.steps == int(ref.stats["num_steps"])
    for k in Y0:
        assert float(run.y[k]) == pytest.approx(float(ref.value[k]), rel=1e-12, abs=1e-12)


def test_progress_and_history_per_step():
    args, y0 = exp_problem()
    calls = []
    run = run_steps(
        solver("lm"),
        exp_decay,
        y0,
        args,
        max_steps=100,
        progress=lambda i, n, losses, done: calls.append((i, n, losses, done)),
    )
    assert [c[0] for c in calls] == list(range(1, run.steps + 1)) and all(
        c[1] == 100 for c in calls
    )
    assert len(run.history) == run.steps + 1
    # one signature with run_steps_batched (and fit / fit_batch): a (1,) array of losses,
    # and how many solves have stopped (1 at the last step only)
    assert all(c[2].shape == (1,) and c[2][0] == h[1] for c, h in zip(calls, run.history[1:]))
    assert [c[3] for c in calls] == [0] * (run.steps - 1) + [1]
    times = [h[0] for h in run.history]
    assert times == sorted(times) and times[0] == 0.0
    # the start's loss is the mean squared residual at y0, computed here independently
    t, data = args
    r0 = y0["A"] * jnp.exp(-y0["k"] * t) + y0["c"] - data
    assert run.history[0][1] == pytest.approx(float(jnp.mean(r0**2)), rel=1e-12)
    assert run.history[-1][1] < 1e-12  # exact data; rtol = 1e-6 on the unknowns
    assert run.compile_s > 0 and run.run_s > 0


def test_out_of_steps_is_reported():
    run = run_steps(solver("lm"), rosenbrock, Y0, None, max_steps=2)
    assert run.steps == 2 and run.result == optx.RESULTS.nonlinear_max_steps_reached


def test_a_non_finite_step_is_reported_and_the_last_finite_iterate_kept():
    def blows_up(y, args):
        return jnp.stack([jnp.exp(1e3 * y["a"]) - 1.0])  # overflows to inf in one gradient step

    run = run_steps(solver("gd"), blows_up, {"a": jnp.array(0.5)}, None, max_steps=20)
    assert run.result != optx.RESULTS.successful
    assert jnp.isfinite(run.y["a"])


def test_batched_steps_match_single_runs():
    """Three exponential fits at once: each ends where its own run ends, stopped fits stay
    put while the others go on, and the steps are counted per fit."""
    import numpy as np

    from jaxfur.fitting import run_steps_batched

    (t, _), y0 = exp_problem()
    datas = [
        a * jnp.exp(-k * t) + c for a, k, c in ((2.5, 1.3, 0.5), (1.0, 0.2, -0.3), (0.7, 3.0, 0.0))
    ]
    args = (jnp.stack([t] * 3), jnp.stack(datas))
    calls = []
    run = run_steps_batched(
        solver("lm"), exp_decay, y0, args, max_steps=100, progress=lambda *c: calls.append(c)
    )
    assert run.converged.all() and not run.failed.any()
    for i, d in enumerate(datas):
        single = run_steps(solver("lm"), exp_decay, y0, (t, d), max_steps=100)
        assert run.steps[i] == single.steps
        for k in y0:
            assert float(run.y[k][i]) == pytest.approx(float(single.y[k]), rel=1e-9)
    assert len(calls) == int(np.max(run.steps)) and calls[-1][3] == 3
    assert len(run.history) == int(np.max(run.steps)) + 1 and run.history[0][1].shape == (3,)
