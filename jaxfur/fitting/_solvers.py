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

SOLVERS = ("lm", "lm-qr", "gn", "bfgs", "gd", "adam")
# step-size tolerances in the unconstrained coordinates: float32 residuals stop improving
# well before 1e-8
RTOL, ATOL = 1e-6, 1e-8
# relative tolerances as MINPACK's (lmder's ftol and gtol), independent of the scale of the
# residuals, so a target in other units converges the same way: a step that lowers the loss
# by less than a millionth of it, or of 1e-8 of the start's (a crawl towards a bound), is
# no progress
FTOL, GTOL = 1e-6, 1e-10
FTOL_START = 1e-8
_MIN_DAMPING = (
    10.0  # times k * eps: the least damping, relative to the unit diagonal of the scaled J^T J
)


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
    """

    rtol: float = RTOL
    atol: float = ATOL
    norm: Callable = optx.max_norm
    tau: float = 1e-3  # initial damping relative to the unit diagonal
    max_step: float = (
        2.0  # the largest step of any unknown (unconstrained units: e^2 = 7.4x for a log)
    )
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
        residual (``stepping.run_lm`` makes all three in one pass over the pixels), and
        ``noise`` the loss's own rounding (what float32 residuals resolve: a reduction
        below it is no reduction). Returns ``(y, state, accepted)``; ``state.r`` is left
        as it was."""
        flat_eval, unravel = ravel_pytree(state.y_eval)
        dt = flat_eval.dtype
        G = G.astype(dt)
        f_eval, actual = jnp.asarray(f_eval, dt), jnp.asarray(actual, dt)
        k = G.shape[0] - 1
        finite = jnp.isfinite(f_eval)
        # gain ratio of the last proposed step (Madsen et al. eq. 3.14b)
        predicted = -(jnp.dot(state.jtr, state.z) + 0.5 * jnp.dot(state.z, state.jtj @ state.z))
        rho = actual / jnp.where(predicted > 0, predicted, 1.0)
        accept = state.first | (finite & (actual > 0) & (predicted > 0))
        # MINPACK's ftol, relative and so independent of the scale of the residuals: the
        # step just taken and its prediction both changed the loss by less than ftol of it
        f_old = jnp.where(state.first, f_eval, state.f_info.f)
        f_scale = jnp.where(f_old > 0, f_old, 1.0)
        f0 = jnp.where(state.first, f_eval, state.f0)
        rel = self.ftol * f_scale
        # ... or a crawl (a step that removes under a tenth of the loss) by less than
        # ftol_start of the start's loss (towards a bound, each step 1 % of a loss 1e-6 of
        # where it began) or than the loss's own rounding
        floor = jnp.maximum(
            jnp.asarray(noise, dt), self.ftol_start * jnp.where(jnp.isfinite(f0), f0, 0.0)
        )
        crawl = jnp.abs(actual) <= jnp.minimum(floor, 0.1 * f_scale)
        small = ((jnp.abs(actual) <= rel) & (predicted <= rel)) | (crawl & (predicted <= floor))
        flat_loss = ~state.first & finite & small & (rho <= 2)

        Gjj, Jr, rr = G[:k, :k], G[:k, k], G[k, k]
        norm2 = jnp.diag(Gjj)
        live = norm2 > jnp.finfo(dt).tiny
        norm = jnp.where(live, jnp.sqrt(jnp.where(live, norm2, 1.0)), 0.0)
        # Marquardt's scaling as in MINPACK: column norms that never decrease, floored at
        # 1e-3 of the largest so that a nearly flat unknown (a sigmoid near its bound) is
        # not amplified into a wild step; an unknown the residual ignores gets no step
        norm = jnp.where(
            state.first,
            norm,
            jnp.maximum(
                norm,
                jnp.where(state.scale > 0, 1 / jnp.where(state.scale > 0, state.scale, 1.0), 0.0),
            ),
        )
        norm = jnp.where(norm > 0, jnp.maximum(norm, 1e-3 * jnp.max(norm)), 0.0)
        new_scale = jnp.where(norm > 0, 1 / jnp.where(norm > 0, norm, 1.0), 0.0)
        new_jtj = Gjj * jnp.outer(new_scale, new_scale)
        new_jtr = Jr * new_scale

        def pick(a, b):
            return jax.tree_util.tree_map(lambda u, v: jnp.where(accept, u, v), a, b)

        y = pick(state.y_eval, y)
        f = jnp.where(accept, jnp.where(finite, f_eval, jnp.inf), state.f_info.f)
        jtj, jtr, scale = pick((new_jtj, new_jtr, new_scale), (state.jtj, state.jtr, state.scale))
        rr_acc = jnp.where(accept, rr, state.rr)
        mu_up = state.mu * jnp.maximum(1 / 3, 1 - (2 * rho - 1) ** 3)
        mu = jnp.where(state.first, state.mu, jnp.where(accept, mu_up, state.mu * state.nu))
        nu = jnp.where(accept, jnp.asarray(2.0, dt), 2 * state.nu)
        eps = jnp.finfo(dt).eps
        mu = jnp.clip(mu, _MIN_DAMPING * k * eps, 1 / eps)
        # Cholesky of J^T J + mu I. Where the images fix only a combination of unknowns,
        # J^T J is singular up to rounding and a small mu can leave it indefinite in float32:
        # then damp harder (x1e3, x1e6) rather than take no step, which would read as converged
        z, solved = jnp.zeros_like(jtr), jnp.array(False)
        for boost in (1.0, 1e3, 1e6):
            L = jnp.linalg.cholesky(jtj + jnp.minimum(mu * boost, 1 / eps) * jnp.eye(k, dtype=dt))
            z_try = -jax.scipy.linalg.cho_solve((L, True), jtr)
            ok = jnp.all(jnp.isfinite(z_try)) & ~solved
            z, mu, solved = (
                jnp.where(ok, z_try, z),
                jnp.where(ok, jnp.minimum(mu * boost, 1 / eps), mu),
                solved | ok,
            )
        # a step box: one wild step would push a sigmoid/exp into saturation, where the
        # Jacobian vanishes and the solve stalls (seen on a dalmatian fit from the default)
        longest = jnp.max(jnp.abs(z * scale))
        z = z * jnp.minimum(1.0, self.max_step / jnp.where(longest > 0, longest, 1.0))
        delta = z * scale
        flat_y = ravel_pytree(y)[0]
        small_step = solved & jnp.all(jnp.abs(delta) <= self.atol + self.rtol * jnp.abs(flat_y))
        # MINPACK's gtol: the cosine between r and every column of J (scale-free)
        small_grad = jnp.max(jnp.abs(jtr)) <= self.gtol * jnp.sqrt(jnp.maximum(rr_acc, 0))
        terminate = (~state.first) & (small_step | small_grad | (f == 0) | flat_loss)
        new_state = _LMState(
            optx.FunctionInfo.Eval(f),
            state.r,
            unravel(flat_y + delta),
            jtj,
            jtr,
            scale,
            z,
            mu,
            nu,
            jnp.array(False),
            terminate,
            rr_acc,
            f0,
        )
        return y, new_state, accept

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
    ``rtol`` relative (Adam has no natural stopping test)."""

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
    """The solver called ``name`` (one of ``SOLVERS``); an optimistix least-squares solver
    or minimiser instance is passed through (e.g. ``optx.Dogleg(rtol, atol)``)."""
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
    return isinstance(s, optx.AbstractLeastSquaresSolver)
