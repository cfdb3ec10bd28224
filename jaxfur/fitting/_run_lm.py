"""Our Levenberg–Marquardt driven from the host: one pass over the pixels per step (the
fit's ``Program``), the k x k update in float64 NumPy (``_lm.update``). Nothing here loads
optimistix: ``jaxfur fit`` with the default solver never imports it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..model._concrete import to_device
from . import _lm
from ._prior import prior_weight
from ._projection import solve_linear

# the one progress callback of every driver (fit, fit_batch, run_steps, run_lm):
# progress(step, max_steps, losses, n_done); losses: (b,) array, one loss per solve
# (b = 1 for one fit); n_done: how many of the b solves have stopped
Progress = Callable[[int, int, np.ndarray, int], None]


@dataclass
class LMRun:
    """``run_lm``'s outcome: the accepted point, the normal equations there (with the
    linear unknowns) for the standard errors, and the run's times and history."""

    y: dict  # the unknowns the solver moved (unconstrained), at the accepted point
    lin: dict  # the linear unknowns (natural) at the accepted point
    converged: bool
    steps: int
    compile_s: float  # waiting for the programs' compiles (or their compiles ahead)
    run_s: float
    history: list
    gram: np.ndarray  # [J r]ᵀ W [J r] at the accepted point, all unknowns, float64
    meat: np.ndarray  # sum over tiles of (Jᵀ psi)(Jᵀ psi)ᵀ at the accepted point
    f: float  # the loss sum rho(r) at the accepted point
    r: object  # the accepted residual (padded)
    finite: bool = True
    prior: dict | None = None  # the prior's fitted ratios and its share of the loss


def _reduce(G, k: int, m: int, active):
    """Variable projection: eliminate the ``m`` linear unknowns (rows ``k .. k+m``) from
    the augmented Gram ``G`` (host, float64) by the Schur complement (Golub-Pereyra,
    Kaufman's form); ``active``: the linear unknowns off their bound 0 (the others are
    held)."""
    if m == 0:
        return G
    keep = np.array(list(range(k)) + [k + m])
    A = G[np.ix_(keep, keep)]
    B = G[keep][:, k : k + m] * active[None, :]
    C = G[k : k + m, k : k + m] * np.outer(active, active) + np.diag(1 - active)
    C = C + 1e-12 * max(float(np.max(np.diag(C))), 1.0) * np.eye(m)
    return A - B @ np.linalg.solve(C, B.T)


def run_lm(
    solver, problem, *, max_steps: int, progress: Progress | None = None, prior=None
) -> LMRun:
    """Our Levenberg-Marquardt on a ``FitProblem``'s programs: one pass over the pixels
    per step gives ``JᵀWJ``, ``JᵀWr``, the loss and the exact reduction, and the update
    (``_lm.update``) runs on the host in float64 (k x k: no program to compile); with
    linear unknowns (``problem.projected``), one primal pass first solves them in closed
    form at the trial point and the step is taken in the others (variable projection).

    Arguments
    ---------
    solver
        Its tolerances: ``_lm.Settings`` or a ``LevenbergMarquardt``.
    problem
        The ``FitProblem``: starts from ``problem.y0`` (and ``lin0``) with ``problem.args``.
    max_steps
        Steps at most.
    progress
        ``progress(step, max_steps, losses, n_done)`` after every step (``losses``: a
        ``(1,)`` array; ``n_done``: 1 once stopped).
    prior
        A ``_prior.PriorTerm`` (or ``None``): its normal equations are added on the host,
        weighted by the images' loss per effective residual at the accepted point
        (``_prior``); the history and ``LMRun.f`` are the images' loss alone.

    Returns
    -------
    An ``LMRun``.
    """
    program = problem.program
    state, fus, delta = problem.args
    vp = bool(program.keys_lin)
    keys, k, m = program.keys_nl, len(program.keys_nl), len(program.keys_lin)
    acc = program.acc
    n = problem.size
    u0 = problem.u0
    lin0 = {kk: float(problem.start_point[kk]) for kk in problem.projected}
    cfg = solver.config()
    eps = float(jnp.finfo(program.dt).eps)  # what the residuals resolve
    st = _lm.init_state(k, np.float64, solver.tau, np.array([u0[kk] for kk in keys], np.float64))

    def as_dict(v):  # host values as device scalars, by transfers (no compile: to_device)
        return {kk: to_device(np.asarray(x, acc)) for kk, x in zip(keys, v)}

    t0 = time.perf_counter()
    lin = {kk: to_device(np.asarray(lin0[kk], acc)) for kk in program.keys_lin}
    # joins the pass and the linear solve compiled ahead (Program._compile_ahead), if so
    r0 = program.compile_all(as_dict(st["y"]), lin, state, fus, delta)
    compile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    r_acc, lin_acc, at_acc = r0, lin, None
    history, steps, converged, finite = [], 0, False, True
    f_img = None  # the images' loss at the accepted point (the prior's weight reads it)
    fp_acc = None  # the prior's ½|r|² there
    n_eff = problem.n_eff  # a reduction over the masks: once, not every step
    while True:
        y_eval = as_dict(st["y_eval"])
        lin_try = lin_acc
        if vp:
            G1 = np.asarray(program.linear_solve_gram(y_eval, state, r_acc, fus, delta))
            solved = solve_linear(G1, program.keys_lin, dict(lin0))
            lin_try = {kk: to_device(np.asarray(v, acc)) for kk, v in solved.items()}
        # the sandwich's tile sums in every pass (~3 % of one): the accepted point's pass
        # then holds everything the report needs, and no pass is made again at the end
        out = program.normal_equations(y_eval, lin_try, state, r_acc, fus, delta, True)
        G, f, actual, noise = jax.device_get((out["G"], out["f"], out["actual"], out["noise"]))
        G = np.asarray(G, np.float64)
        if vp:
            active = np.array([float(lin_try[kk]) > 0 for kk in program.keys_lin], np.float64)
            G = _reduce(G, k, m, active)
        f_eval = float(f)
        if prior:  # one weight for both ends of the step: the accepted point's
            c = prior_weight(f_eval if f_img is None else f_img, n_eff)
            Gp, fp = prior.gram(st["y_eval"])
            G = G + c * Gp
            f, actual = f + c * fp, actual + c * ((fp if fp_acc is None else fp_acc) - fp)
        st, accept, term = _lm.update(st, G, f, actual, noise, cfg, eps, np)
        if accept:  # the point becomes y_eval itself, with lin_try
            r_acc, lin_acc, at_acc = out["r"], lin_try, out
            f_img = f_eval if np.isfinite(f_eval) else f_img
            fp_acc = fp if prior else None
        loss = 2 * float(st["f"] if f_img is None else f_img) / n
        if not history:
            history.append((0.0, loss))
        else:
            steps += 1
            history.append((time.perf_counter() - t0, loss))
            if progress is not None:
                progress(steps, max_steps, np.array([loss]), int(bool(term)))
        if not np.isfinite(float(f)) and not history[1:]:  # the start itself is not finite
            finite = False
            break
        if bool(term):
            converged = True
            break
        if steps >= max_steps:
            break
    run_s = time.perf_counter() - t0
    # the full normal equations (with the linear unknowns) and the sandwich's tile sums at
    # the solution: those of its own pass (G, meat and f do not depend on r_old)
    final = at_acc
    prior_out = None
    if prior and f_img is not None:
        fp = fp_acc * prior_weight(f_img, n_eff)
        prior_out = {
            "ratios": prior.ratios(st["y"]),
            "loss": 2 * fp / n,  # in the units of the images' loss (history, FitResult.loss)
            "share": fp / f_img if f_img > 0 else None,  # of the images' loss
        }
    return LMRun(
        {kk: np.float64(v) for kk, v in zip(keys, st["y"])},
        {kk: np.float64(v) for kk, v in jax.device_get(lin_acc).items()},
        converged,
        steps,
        compile_s,
        run_s,
        history,
        np.asarray(jax.device_get(final["G"]), np.float64),
        np.asarray(jax.device_get(final["meat"]), np.float64),
        float(final["f"]),
        r_acc,
        finite,
        prior_out,
    )
