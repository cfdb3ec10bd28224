"""The solvers of ``jaxfur.solvers`` on problems with known solutions (float64: x64 is on)."""

import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from jaxfur.fitting import SOLVERS, Adam, LevenbergMarquardt
from jaxfur.fitting._solvers import solver


def rosenbrock(y, args):
    # minimum 0 at (1, 1); the classic curved valley
    return jnp.stack([10 * (y["b"] - y["a"] ** 2), 1 - y["a"]])


def exp_decay(y, args):
    t, data = args
    return y["A"] * jnp.exp(-y["k"] * t) + y["c"] - data


def exp_problem():
    t = jnp.linspace(0.0, 4.0, 50)
    data = 2.5 * jnp.exp(-1.3 * t) + 0.5  # exact data: A = 2.5, k = 1.3, c = 0.5
    return (t, data), {"A": jnp.array(1.0), "k": jnp.array(0.5), "c": jnp.array(0.0)}


@pytest.mark.parametrize("name", ["lm", "lm-qr"])
def test_levenberg_marquardt_through_optimistix(name):
    sol = optx.least_squares(
        rosenbrock,
        solver(name),
        {"a": jnp.array(-1.2), "b": jnp.array(1.0)},
        max_steps=200,
        throw=False,
    )
    assert sol.result == optx.RESULTS.successful
    assert float(sol.value["a"]) == pytest.approx(1.0, abs=1e-6)
    assert float(sol.value["b"]) == pytest.approx(1.0, abs=1e-6)


def test_lm_recovers_an_exponential_fit_like_the_stock_solver():
    args, y0 = exp_problem()
    ours = optx.least_squares(
        exp_decay, LevenbergMarquardt(rtol=1e-10, atol=1e-12), y0, args, max_steps=200
    )
    stock = optx.least_squares(
        exp_decay, optx.LevenbergMarquardt(rtol=1e-10, atol=1e-12), y0, args, max_steps=200
    )
    for k, v in {"A": 2.5, "k": 1.3, "c": 0.5}.items():
        assert float(ours.value[k]) == pytest.approx(v, rel=1e-8)
        assert float(ours.value[k]) == pytest.approx(float(stock.value[k]), rel=1e-8)


def test_lm_on_a_rank_deficient_problem_stays_finite():
    """Only a + b is determined: the damping floor keeps the normal equations solvable."""

    def r(y, args):
        return jnp.stack([y["a"] + y["b"] - 2.0, 2 * (y["a"] + y["b"]) - 4.0])

    sol = optx.least_squares(
        r,
        LevenbergMarquardt(),
        {"a": jnp.array(5.0), "b": jnp.array(-1.0)},
        max_steps=100,
        throw=False,
    )
    assert np.isfinite(float(sol.value["a"])) and np.isfinite(float(sol.value["b"]))
    assert float(sol.value["a"] + sol.value["b"]) == pytest.approx(2.0, abs=1e-6)
    # the minimum-norm-change solution: the step is along (1, 1) only
    assert float(sol.value["a"] - sol.value["b"]) == pytest.approx(6.0, abs=1e-6)


def test_lm_leaves_an_unknown_the_residual_ignores_alone():
    def r(y, args):
        return jnp.stack([y["a"] - 3.0, 0.0 * y["unused"]])

    sol = optx.least_squares(
        r, LevenbergMarquardt(), {"a": jnp.array(0.0), "unused": jnp.array(0.7)}, max_steps=50
    )
    assert float(sol.value["a"]) == pytest.approx(3.0, abs=1e-8 + 1e-6 * 3.0)  # atol + rtol |y|
    assert float(sol.value["unused"]) == 0.7


def test_lm_rejects_a_step_into_non_finite_values():
    """Past y = 1 the residual is NaN: LM must back off, not accept the NaN."""

    def r(y, args):
        x = y["x"]
        return jnp.stack(
            [jnp.where(x < 1.0, jnp.sqrt(jnp.where(x < 1.0, 1.0 - x, 1.0)), jnp.nan) - 0.1]
        )

    sol = optx.least_squares(
        r, LevenbergMarquardt(), {"x": jnp.array(0.0)}, max_steps=200, throw=False
    )
    assert float(sol.value["x"]) == pytest.approx(0.99, abs=1e-6)


def test_adam_minimises_a_quadratic():
    def f(y, args):
        return jnp.sum((y - jnp.array([1.0, -2.0])) ** 2)

    sol = optx.minimise(f, Adam(learning_rate=0.05), jnp.zeros(2), max_steps=5000, throw=False)
    np.testing.assert_allclose(np.asarray(sol.value), [1.0, -2.0], atol=1e-4)


def test_solver_names():
    """Each name gives the solver the README's table describes; an instance passes through."""
    kinds = {
        "lm": LevenbergMarquardt,  # ours (exact reduction, Cholesky with a damping floor)
        "lm-qr": optx.LevenbergMarquardt,  # optimistix's own (QR)
        "gn": optx.GaussNewton,
        "bfgs": optx.BFGS,
        "gd": optx.GradientDescent,
        "adam": Adam,
    }
    assert tuple(SOLVERS) == tuple(kinds)
    for name, kind in kinds.items():
        assert type(solver(name)) is kind, name
    dogleg = optx.Dogleg(rtol=1e-6, atol=1e-8)
    assert solver(dogleg) is dogleg
    with pytest.raises(ValueError, match="unknown solver 'adamw'; choose from lm, lm-qr"):
        solver("adamw")
