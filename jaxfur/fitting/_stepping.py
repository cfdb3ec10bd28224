"""Run an optimistix solver one compiled step at a time.

``optimistix.least_squares`` runs the whole solve inside one ``while_loop``: fast, but the
caller learns nothing until it ends. Fitting images is slow enough that a user wants a
progress bar per step and the loss against wall time, so ``run_steps`` drives the same
``solver.init / step / terminate`` protocol from Python: one jit-compiled step per call
(compiled ahead of time, so compile and run time are reported separately), reading back
only the loss. The step is the solver's own, so the iterates are those of
``least_squares``; what a Python loop costs is one dispatch per step (~0.1 ms).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._run_lm import Progress  # noqa: F401  (every driver's callback)
from ._solvers import is_least_squares

_OPTIONS: dict = {}
_TAGS: frozenset = frozenset()


@dataclass
class StepRun:
    """``run_steps``' outcome: the last accepted iterate ``y``, the optimistix ``result``,
    the ``steps`` taken, ``compile_s`` and ``run_s`` seconds and the ``history``."""

    y: object
    result: object  # optimistix.RESULTS
    steps: int
    compile_s: float
    run_s: float
    history: list = field(
        default_factory=list
    )  # (seconds since the first step began, mean squared residual)


def _strong(tree):
    """Arrays without weak types, so the compiled step accepts its own outputs."""
    return jax.tree_util.tree_map(
        lambda x: jax.device_put(np.asarray(x)) if eqx.is_array(x) else x, tree
    )  # NumPy: never weak


def _objective(solver, residual):
    """``fn(y, args) -> (out, aux)`` as optimistix wants it: the residuals for a
    least-squares solver, ``0.5 * sum r^2`` for a minimiser."""
    if is_least_squares(solver):
        return lambda y, a: (residual(y, a), None)
    return lambda y, a: (0.5 * jnp.sum(residual(y, a) ** 2), None)


def _after_step(solver, fn, y, a, new_y, new_state, n: int):
    """What every step returns besides the iterate: the state's arrays, the stopping test
    (as optimistix's own loop: the old iterate with the new state), the result (non-finite
    iterates fail) and the loss."""
    terminate, result = solver.terminate(fn, y, a, _OPTIONS, new_state, _TAGS)
    finite = jnp.all(
        jnp.stack([jnp.all(jnp.isfinite(v)) for v in jax.tree_util.tree_leaves(new_y)])
    )
    result = optx.RESULTS.where(finite, result, optx.RESULTS.nonfinite)
    return eqx.partition(new_state, eqx.is_array)[0], terminate, result, _loss_of(new_state, n)


def _loss_of(state, n: int):
    info = state.f_info
    if isinstance(info, optx.FunctionInfo.ResidualJac):
        return jnp.sum(info.residual**2) / n
    return 2 * info.f / n  # the minimisers see 0.5 * sum r^2


def run_steps(
    solver,
    residual: Callable,
    y0,
    args,
    *,
    max_steps: int,
    progress: Progress | None = None,
    jacobian: Callable | None = None,
) -> StepRun:
    """Minimise ``sum(residual(y, args)**2)`` with ``solver``, one compiled step per
    call; ``progress(step, max_steps, losses, n_done)`` after every step (``losses``: a
    ``(1,)`` array of the mean squared residual; ``n_done``: 1 once the solve has stopped,
    as ``run_steps_batched`` calls it). ``history`` holds the mean squared residual at the
    start and after every step, with its wall time.

    Arguments
    ---------
    solver
        An optimistix least-squares solver or minimiser (``solvers.solver``).
    residual
        ``residual(y, args)``: the residuals (any shape), e.g. ``FitProblem.residual``.
    y0
        The start (a pytree of arrays).
    args
        The data ``residual`` takes (arguments of the compiled step, not constants).
    max_steps
        Steps at most.
    progress
        The callback, or ``None``.
    jacobian
        ``jacobian(y) -> (J, r)``, if given, is the caller's compiled residual and Jacobian
        (unknowns in ``ravel_pytree`` order, as ``LevenbergMarquardt.evaluate``): it gives
        the start's loss, and a solver with an ``update`` half (our LM) then runs as
        ``update(jacobian(trial point))``, so that the expensive pass is compiled once for
        the solve and whatever else the caller needs it for (the standard errors).

    Returns
    -------
    A ``StepRun``: a failed (non-finite) step keeps the last finite iterate; running out
    of steps gives ``RESULTS.nonlinear_max_steps_reached``.
    """
    n = jax.eval_shape(residual, y0, args).size
    fn = _objective(solver, residual)

    t0 = time.perf_counter()
    out_struct = jax.eval_shape(lambda: fn(y0, args)[0])
    state0 = solver.init(fn, y0, args, _OPTIONS, out_struct, None, _TAGS)
    dyn0, static = eqx.partition(_strong(state0), eqx.is_array)

    def step(y, dyn, a):
        new_y, new_state, _ = solver.step(fn, y, a, _OPTIONS, eqx.combine(dyn, static), _TAGS)
        return new_y, *_after_step(solver, fn, y, a, new_y, new_state, n)

    def mean_square(y, a):
        r = residual(y, a)
        return jnp.sum(r * r) / n

    def update(y, dyn, J, r):
        new_y, new_state = solver.update(y, eqx.combine(dyn, static), J, r)
        return new_y, *_after_step(solver, fn, y, args, new_y, new_state, n)

    y0 = _strong(y0)
    split = jacobian is not None and hasattr(solver, "update")
    r0 = None
    if split:
        J0, r0 = jacobian(y0)  # also the start's loss, below
        update_c = jax.jit(update).lower(y0, dyn0, J0, r0).compile()

        def step_c(y, dyn, a):
            J, r = jacobian(eqx.combine(dyn, static).y_eval)
            return update_c(y, dyn, J, r)
    else:
        step_c = jax.jit(step).lower(y0, dyn0, args).compile()
    mean_square_c = jax.jit(mean_square).lower(y0, args).compile() if jacobian is None else None
    compile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    if mean_square_c is not None:
        start = float(mean_square_c(y0, args))
    else:
        r0 = jacobian(y0)[1] if r0 is None else r0
        start = float(np.sum(np.square(np.asarray(r0, np.float64)))) / n
    history = [(0.0, start)]
    y, dyn, result, steps, terminate = y0, dyn0, optx.RESULTS.successful, 0, False
    while steps < max_steps:
        new_y, dyn, terminate, result, value = step_c(y, dyn, args)
        steps += 1
        terminate, ok, value = jax.device_get(
            (terminate, result == optx.RESULTS.successful, value)
        )  # one sync
        history.append((time.perf_counter() - t0, float(value)))
        if progress is not None:
            progress(steps, max_steps, np.array([history[-1][1]]), int(bool(terminate) or not ok))
        if not ok:
            break  # keep the last finite iterate
        y = new_y
        if terminate:
            break
    run_s = time.perf_counter() - t0
    if result == optx.RESULTS.successful and not bool(terminate):
        result = optx.RESULTS.nonlinear_max_steps_reached
    return StepRun(y, result, steps, compile_s, run_s, history)


@dataclass
class BatchStepRun:
    """``run_steps_batched``' outcome, per fit along a leading axis (see the fields)."""

    y: object  # the unknowns, with a leading batch axis
    converged: object  # (b,) bool: the solver's stopping test was met
    # (b,) bool: a step went non-finite or the solver failed (y is the last finite iterate)
    failed: object
    steps: object  # (b,) int: the steps each fit took
    compile_s: float
    run_s: float
    history: list = field(default_factory=list)  # (seconds, (b,) mean squared residuals) per step


def run_steps_batched(
    solver,
    residual: Callable,
    y0,
    args,
    *,
    max_steps: int,
    progress: Progress | None = None,
    sharding=None,
) -> BatchStepRun:
    """Many independent solves from the same start: ``vmap`` of one solver step per call,
    so a batch reports progress per step too. A fit that has stopped (converged or failed)
    is frozen while the others go on, as under optimistix's vmapped ``while_loop``.

    Arguments
    ---------
    solver, residual
        As ``run_steps``'.
    y0
        The start, shared by every solve.
    args
        The data, with a leading batch axis on every leaf.
    max_steps
        Steps at most.
    progress
        ``progress(step, max_steps, losses, n_done)``: ``losses`` ``(b,)``, ``n_done`` the
        solves that have stopped.
    sharding
        A ``jax.sharding.Sharding`` of the batch axis (places the batch on devices), or
        ``None``.

    Returns
    -------
    A ``BatchStepRun``.
    """
    b = jax.tree_util.tree_leaves(args)[0].shape[0]
    args0 = jax.tree_util.tree_map(lambda x: x[0], args)
    n = jax.eval_shape(residual, y0, args0).size
    fn = _objective(solver, residual)

    t0 = time.perf_counter()
    out_struct = jax.eval_shape(lambda: fn(y0, args0)[0])
    dyn0, static = eqx.partition(
        _strong(solver.init(fn, y0, args0, _OPTIONS, out_struct, None, _TAGS)), eqx.is_array
    )

    def batch(tree):
        out = jax.tree_util.tree_map(lambda x: jnp.repeat(jnp.asarray(x)[None], b, axis=0), tree)
        return out if sharding is None else jax.device_put(out, sharding)

    def one(y, dyn, a):
        new_y, new_state, _ = solver.step(fn, y, a, _OPTIONS, eqx.combine(dyn, static), _TAGS)
        new_dyn, terminate, result, loss = _after_step(solver, fn, y, a, new_y, new_state, n)
        return new_y, new_dyn, terminate, result == optx.RESULTS.successful, loss

    def step(y, dyn, a, done, failed, steps, last):
        new_y, new_dyn, terminate, ok, loss = jax.vmap(one)(y, dyn, a)
        loss = jnp.where(done, last, loss)  # a stopped fit keeps its last loss

        def keep(new, old, where):
            return jax.tree_util.tree_map(
                lambda u, v: jnp.where(jnp.reshape(where, (b,) + (1,) * (u.ndim - 1)), v, u),
                new,
                old,
            )

        y = keep(new_y, y, done | ~ok)  # a failed step keeps the last finite iterate
        dyn = keep(new_dyn, dyn, done)
        steps = steps + (~done).astype(steps.dtype)
        failed = failed | (~done & ~ok)
        done = done | terminate | ~ok
        return y, dyn, done, failed, steps, loss

    def mean_square(y, a):
        r = jax.vmap(residual)(y, a)
        return jnp.sum(jnp.reshape(r * r, (b, -1)), axis=1) / n

    yb, dynb = batch(y0), batch(dyn0)
    flags = batch(jnp.zeros((), bool))
    steps0 = batch(jnp.zeros((), jnp.int32))
    loss_c = jax.jit(mean_square).lower(yb, args).compile()
    t1 = time.perf_counter()
    loss0 = loss_c(yb, args)
    t_first = time.perf_counter() - t1
    step_c = jax.jit(step).lower(yb, dynb, args, flags, flags, steps0, loss0).compile()
    compile_s = time.perf_counter() - t0 - t_first

    t0 = time.perf_counter() - t_first
    history = [(0.0, np.asarray(loss0))]
    y, dyn, done, failed, steps, loss = yb, dynb, flags, flags, steps0, loss0
    for i in range(max_steps):
        y, dyn, done, failed, steps, loss = step_c(y, dyn, args, done, failed, steps, loss)
        done_h, loss_h = jax.device_get((done, loss))
        history.append((time.perf_counter() - t0, np.asarray(loss_h)))
        if progress is not None:
            progress(i + 1, max_steps, history[-1][1], int(done_h.sum()))
        if done_h.all():
            break
    run_s = time.perf_counter() - t0
    done, failed, steps = (np.asarray(v) for v in jax.device_get((done, failed, steps)))
    return BatchStepRun(y, done & ~failed, failed, steps, compile_s, run_s, history)
