"""The solvers ``fit`` chooses by name, all optimistix solvers (``init / step /
terminate`` under ``optimistix.least_squares``/``minimise``, or ``stepping.run_steps``).

- ``lm``: ``LevenbergMarquardt`` below, written for fur fits: few unknowns (k ≲ 20) and
  many residuals (n = targets × 3 × h × w, ~4e5 at 256²). The Jacobian comes from one
  fused forward-mode pass and the damped step from the k × k normal equations; optimistix's
  stock LM linearises (``jax.linearize``), materialises the Jacobian from the linear
  function and solves the ``(n + k) × k`` damped system by QR on every trial step: 2.7–4.8×
  the run time of ``lm`` at 64²–512² here (``benchmarks/bench_fit.py``).
- ``lm-qr``: ``optimistix.LevenbergMarquardt`` as shipped, for comparison and for badly
  conditioned problems in float64.
- ``gn``, ``bfgs``, ``gd``: optimistix's ``GaussNewton``, ``BFGS``, ``GradientDescent``.
- ``adam``: Adam as an ``optimistix.AbstractMinimiser`` (optimistix offers Adam only
  through optax, which is not a dependency), the first-order baseline.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Bool, Float, Int

from . import _lm
from ._lm import ATOL, FTOL, FTOL_START, GTOL, MAX_STEP, PHOTO_FTOL, RTOL, SOLVERS, TAU  # noqa: F401


class _LMState(eqx.Module):
    f_info: optx.FunctionInfo.Eval  # 0.5 |r|^2 at the accepted iterate
    r: Any  # the residuals at the accepted iterate (for an exact reduction, below)
    y_eval: Any  # the trial point the next step evaluates
    jtj: Float[Array, "k k"]  # column-scaled J^T J at the accepted iterate
    jtr: Float[Array, " k"]  # column-scaled J^T r
    scale: Float[Array, " k"]  # 1 / |column of J|
    z: Float[Array, " k"]  # the last proposed step, scaled
    mu: Float[Array, ""]  # damping, relative to the unit diagonal
    nu: Float[Array, ""]  # growth factor of mu after a rejection
    first: Bool[Array, ""]
    terminate: Bool[Array, ""]
    rr: Float[Array, ""]  # |r|² (weighted) at the accepted iterate, for the gtol test
    f0: Float[Array, ""]  # the loss at the start


def _gram(J, r):
    """``JᵀJ`` and ``Jᵀr`` for a Jacobian of shape ``residual shape + (k,)``, as one sum
    per pair of columns: on XLA CPU these fuse into the Jacobian's own loop, where an
    ``einsum`` over the image axes transposes first (11 vs 55 ms at 2 × 256², k = 6)."""
    k = J.shape[-1]
    cols = [J[..., i] for i in range(k)]
    G = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            G[i][j] = G[j][i] = jnp.sum(cols[i] * cols[j])
    return jnp.stack([jnp.stack(row) for row in G]), jnp.stack([jnp.sum(c * r) for c in cols])


class LevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg–Marquardt for few unknowns and many residuals.

    Each step evaluates the residual and its Jacobian at the trial point in one
    forward-mode pass (``jacfwd``: k tangents through the fused shading kernel), accepts
    the point if the loss fell, and solves the damped normal equations
    ``(JᵀJ + μ I) z = -Jᵀr`` of the k unknowns by Cholesky, with the Jacobian's columns
    scaled to unit norm (Marquardt's scaling) and ``μ ≥ 10·k·eps``, raised further where
    the Cholesky fails, which keeps float32 well posed where the images fix only a
    combination of unknowns. ``μ`` follows Nielsen's
    rule (K. Madsen, H. B. Nielsen, O. Tingleff, *Methods for non-linear least squares
    problems*, 2004, eq. 2.21 and Algorithm 3.16): ``μ·max(1/3, 1 − (2ρ − 1)³)`` after a
    success with gain ratio ``ρ``, ``μ·ν, ν ← 2ν`` after a failure; no unknown moves more
    than ``max_step`` in one step (the gain ratio uses the step taken). Stops when every
    unknown's next step is below ``atol + rtol·|y_i|``, when a step and its prediction
    both change the loss by less than ``ftol`` of it (or ``ftol_start`` of the start's
    loss, or the loss's rounding, when known), or when the gradient is orthogonal
    to the residual to ``gtol`` (MINPACK's three tests: scale-free, so the same problem in
    other units, or read from a PNG instead of a ``.npy``, stops the same way).

    Arguments
    ---------
    rtol, atol
        The step test: every unknown's next step below ``atol + rtol·|y_i|``.
    norm
        Optimistix's norm field (unused by the tests above; kept for the interface).
    tau
        The initial damping, relative to the unit diagonal.
    max_step
        The largest step of any unknown (unconstrained units: ``e²`` = 7.4x for a log).
    ftol, ftol_start
        The loss test: a step that changes the loss by less than ``ftol`` of it, or (a
        crawl) by less than ``ftol_start`` of the start's loss.
    gtol
        The gradient test: the cosine between the residual and every Jacobian column.
    """

    rtol: float = RTOL
    atol: float = ATOL
    norm: Callable = optx.max_norm
    tau: float = TAU  # initial damping relative to the unit diagonal
    max_step: float = MAX_STEP  # the largest step of any unknown (unconstrained units)
    ftol: float = FTOL  # relative reduction of the loss below which a step counts as none
    ftol_start: float = FTOL_START  # the same, relative to the loss at the start
    gtol: float = GTOL  # cosine between the residual and every Jacobian column

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        flat = ravel_pytree(y)[0]
        k, dt = flat.size, flat.dtype
        z = jnp.zeros((k,), dt)
        r0 = jnp.zeros(f_struct.shape, f_struct.dtype)
        return _LMState(
            optx.FunctionInfo.Eval(jnp.array(jnp.inf, dt)),
            r0,
            y,
            jnp.zeros((k, k), dt),
            z,
            jnp.ones((k,), dt),
            z,
            jnp.array(self.tau, dt),
            jnp.array(2.0, dt),
            jnp.array(True),
            jnp.array(False),
            jnp.array(0.0, dt),
            jnp.array(jnp.inf, dt),
        )

    def step(self, fn, y, args, options, state, tags):
        J, r, aux = self.evaluate(fn, state.y_eval, args)
        y, state = self.update(y, state, J, r)
        return y, state, aux

    @staticmethod
    def evaluate(fn, y, args):
        """The heavy half of a step: residual and Jacobian (residual shape + ``(k,)``, the
        unknowns in ``ravel_pytree`` order) at ``y`` in one forward-mode pass."""
        flat, unravel = ravel_pytree(y)

        def r_of(x):
            r, aux = fn(unravel(x), args)
            return r, (r, aux)

        J, (r, aux) = jax.jacfwd(r_of, has_aux=True)(flat)
        return J, r, aux

    def update(self, y, state: _LMState, J, r):
        """The light half: accept or reject the trial point, damp, solve for the next one.
        (``stepping.run_steps`` compiles the halves apart when it is handed a compiled
        ``evaluate``, so that a fit compiles the Jacobian once for the solve and the
        standard errors.)"""
        G, Jr = _gram(J, r)
        rr = jnp.sum(r * r)
        aug = jnp.block([[G, Jr[:, None]], [Jr[None, :], rr[None, None]]])
        # the actual reduction as 0.5 sum (r_old - r)(r_old + r), not f_old - f: near the
        # solution the difference of two float32 sums of 1e5-1e6 squares is rounding noise,
        # which rejects good steps until the damping stalls the solve short of the minimum
        actual = 0.5 * jnp.sum((state.r - r) * (state.r + r))
        y, new_state, accept = self.update_gram(y, state, aug, 0.5 * rr, actual)
        r_acc = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), r, state.r)
        return y, eqx.tree_at(lambda s: s.r, new_state, r_acc)

    def update_gram(self, y, state: _LMState, G, f_eval, actual, noise=0.0):
        """One LM update from the normal equations of the trial point ``state.y_eval``:
        ``G`` is ``[J r]ᵀ W [J r]`` (``(k + 1) x (k + 1)``, unknowns in ``ravel_pytree``
        order, the residual last), ``f_eval`` the loss there (``0.5 |r|²`` or a robust
        ``sum rho``) and ``actual`` the reduction from the accepted point, computed per
        residual, and ``noise`` the loss's own rounding (what float32 residuals resolve:
        a reduction below it is no reduction). Returns ``(y, state, accepted)``;
        ``state.r`` is left as it was. The arithmetic is ``_lm.update`` (shared with
        ``_run_lm.run_lm``, which runs it on the host)."""
        flat_eval, unravel = ravel_pytree(state.y_eval)
        dt = flat_eval.dtype
        st = dict(
            y=ravel_pytree(y)[0], y_eval=flat_eval, f=state.f_info.f, jtj=state.jtj,
            jtr=state.jtr, scale=state.scale, z=state.z, mu=state.mu, nu=state.nu,
            first=state.first, rr=state.rr, f0=state.f0,
        )  # fmt: skip
        eps = float(jnp.finfo(dt).eps)
        new, accept, terminate = _lm.update(st, G, f_eval, actual, noise, self.config(), eps, jnp)
        new_state = _LMState(
            optx.FunctionInfo.Eval(new["f"]),
            state.r,
            unravel(new["y_eval"]),
            new["jtj"],
            new["jtr"],
            new["scale"],
            new["z"],
            new["mu"],
            new["nu"],
            new["first"],
            terminate,
            new["rr"],
            new["f0"],
        )
        return unravel(new["y"]), new_state, accept

    def config(self) -> dict:
        """The tolerances ``_lm.update`` reads."""
        return _lm.config_of(self)

    def terminate(self, fn, y, args, options, state, tags):
        return state.terminate, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


class _AdamState(eqx.Module):
    f_info: optx.FunctionInfo.Eval
    m: Any
    v: Any
    t: Int[Array, ""]
    flat: Bool[Array, ""]


class Adam(optx.AbstractMinimiser):
    """Adam on the scalar loss. "Converged" when a step changes the loss by less than
    ``rtol`` relative (Adam has no natural stopping test).

    Arguments
    ---------
    rtol, atol
        The stopping test: ``|f_old - f| <= rtol·|f| + atol``.
    norm
        Optimistix's norm field.
    learning_rate, b1, b2, eps
        Adam's step size, moment decay rates and denominator floor (Kingma & Ba 2015).
    """

    rtol: float = 1e-7
    atol: float = 0.0
    norm: Callable = optx.max_norm
    learning_rate: float = 0.02
    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-12

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        z = jax.tree_util.tree_map(jnp.zeros_like, y)
        f0 = jnp.full(f_struct.shape, jnp.inf, f_struct.dtype)
        return _AdamState(optx.FunctionInfo.Eval(f0), z, z, jnp.array(0), jnp.array(False))

    def step(self, fn, y, args, options, state, tags):
        (f, aux), g = jax.value_and_grad(fn, has_aux=True)(y, args)
        t = state.t + 1
        tf = t.astype(f.dtype)
        m = jax.tree_util.tree_map(lambda a, b: self.b1 * a + (1 - self.b1) * b, state.m, g)
        v = jax.tree_util.tree_map(lambda a, b: self.b2 * a + (1 - self.b2) * b * b, state.v, g)

        def update(p, a, b):
            return p - self.learning_rate * (a / (1 - self.b1**tf)) / (
                jnp.sqrt(b / (1 - self.b2**tf)) + self.eps
            )

        y = jax.tree_util.tree_map(update, y, m, v)
        flat = jnp.abs(state.f_info.f - f) <= self.rtol * jnp.abs(f) + self.atol
        return y, _AdamState(optx.FunctionInfo.Eval(f), m, v, t, flat), aux

    def terminate(self, fn, y, args, options, state, tags):
        return state.flat, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def solver(name):
    """The solver of a name.

    Arguments
    ---------
    name
        One of ``SOLVERS``, or an optimistix least-squares solver or minimiser instance,
        passed through (e.g. ``optx.Dogleg(rtol, atol)``).

    Returns
    -------
    The solver. An unknown name raises ``ValueError`` listing ``SOLVERS``.
    """
    if isinstance(name, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        return name
    if name == "lm":
        return LevenbergMarquardt()
    if name == "lm-qr":
        return optx.LevenbergMarquardt(rtol=RTOL, atol=ATOL)
    if name == "gn":
        return optx.GaussNewton(rtol=RTOL, atol=ATOL)
    if name == "bfgs":
        return optx.BFGS(rtol=RTOL, atol=ATOL)
    if name == "gd":
        return optx.GradientDescent(learning_rate=3e-3, rtol=RTOL, atol=ATOL)
    if name == "adam":
        return Adam()
    raise ValueError(f"unknown solver {name!r}; choose from {', '.join(SOLVERS)}")


def is_least_squares(s) -> bool:
    """Whether ``s`` is a least-squares solver (else a minimiser of ``0.5 |r|²``)."""
    return isinstance(s, optx.AbstractLeastSquaresSolver)
