"""One Levenberg–Marquardt update from the normal equations, for NumPy or JAX arrays.

The same function serves ``LevenbergMarquardt.update_gram`` (JAX, inside optimistix's
loops) and ``_run_lm.run_lm`` (NumPy on the host: a k x k update costs microseconds and
no compile, where its XLA program took 1.8 s to compile in a fresh process). The state is a
dict of flat arrays: ``y`` (accepted point), ``y_eval`` (the trial point the normal
equations ``G`` are of), ``f`` (loss at ``y``), ``jtj``, ``jtr`` (scaled normal equations at
``y``), ``scale``, ``z`` (last scaled step), ``mu``, ``nu``, ``first``, ``rr`` (``|r|²`` at
``y``) and ``f0`` (the start's loss). See ``LevenbergMarquardt`` for the method.
"""

from __future__ import annotations

import dataclasses

import numpy as np

# the solvers ``fit`` chooses by name (``_solvers.solver``); here, where naming one loads no
# optimistix: ``jaxfur fit`` with the default ``lm`` never imports it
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
# The loss test of a fit to an image the model did not make (``target_kind="photo"``):
# the model cannot reach the target, its loss ends at the mismatch, and the last steps
# before ftol = 1e-6 remove ~1e-3 of it (mean ΔE*ab changes in the fourth digit): on the
# strand dog 4 of 30 steps (it stops after 26). 3e-4 rather than 1e-4: on the ten strand
# targets the mean blurred ΔE*ab moved 2.135 -> 2.139 and the strand sphere's fit took 34
# steps where it took 54 (a tail of steps each removing 1-2e-4 of the loss, half of them
# rejected)
PHOTO_FTOL = 3e-4
TAU = 1e-3  # the initial damping, relative to the unit diagonal
MAX_STEP = 2.0  # the largest step of any unknown (unconstrained units: e^2 = 7.4x for a log)
MIN_DAMPING = 10.0  # times k eps: the least damping, relative to the unit diagonal


@dataclasses.dataclass(frozen=True)
class Settings:
    """The tolerances of our Levenberg–Marquardt (``LevenbergMarquardt``'s fields, which
    documents them): what ``_run_lm.run_lm`` reads, without the optimistix solver."""

    rtol: float = RTOL
    atol: float = ATOL
    tau: float = TAU
    max_step: float = MAX_STEP
    ftol: float = FTOL
    ftol_start: float = FTOL_START
    gtol: float = GTOL

    def config(self) -> dict:
        """The tolerances ``update`` reads."""
        return config_of(self)


def config_of(s) -> dict:
    """The tolerances ``update`` reads, from ``Settings`` or a ``LevenbergMarquardt``."""
    names = ("rtol", "atol", "ftol", "ftol_start", "gtol", "max_step")
    return {n: getattr(s, n) for n in names}


def _np_solve(A, b):
    """``A⁻¹ b`` by Cholesky; NaN where ``A`` is not positive definite (as JAX's)."""
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return np.full_like(b, np.nan)
    return np.linalg.solve(L.T, np.linalg.solve(L, b))


def _jnp_solve(A, b):
    import jax

    L = jax.numpy.linalg.cholesky(A)
    return jax.scipy.linalg.cho_solve((L, True), b)


def init_state(k: int, dt, tau: float, y, xp=np) -> dict:
    """The state before the first update.

    Arguments
    ---------
    k
        The number of unknowns.
    dt
        The state's dtype.
    tau
        The initial damping.
    y
        ``(k,)``: the start.
    xp
        ``numpy`` or ``jax.numpy``.

    Returns
    -------
    The state dict (module doc).
    """
    z = xp.zeros((k,), dt)
    return dict(
        y=y, y_eval=y, f=xp.asarray(np.inf, dt), jtj=xp.zeros((k, k), dt), jtr=z,
        scale=xp.ones((k,), dt), z=z, mu=xp.asarray(tau, dt), nu=xp.asarray(2.0, dt),
        first=xp.asarray(True), rr=xp.asarray(0.0, dt), f0=xp.asarray(np.inf, dt),
    )  # fmt: skip


def update(st: dict, G, f_eval, actual, noise, cfg: dict, eps: float, xp=np):
    """``(new state, accepted, terminate)`` from the normal equations of ``st["y_eval"]``:
    ``G = [J r]ᵀ W [J r]`` (the residual last), the loss ``f_eval`` there, ``actual`` the
    reduction from the accepted point and ``noise`` the loss's rounding. ``cfg``: ``rtol,
    atol, ftol, ftol_start, gtol, max_step``; ``eps`` of the precision the residuals have.

    Arguments
    ---------
    st
        The state (``init_state``'s, or the last update's).
    G, f_eval, actual, noise
        As above, at ``st["y_eval"]``.
    cfg, eps
        As above.
    xp
        ``numpy`` (host) or ``jax.numpy`` (traced).

    Returns
    -------
    ``(state, accepted, terminate)``.
    """
    solve = _np_solve if xp is np else _jnp_solve
    dt = st["jtr"].dtype
    G = xp.asarray(G, dt)
    f_eval, actual, noise = (xp.asarray(v, dt) for v in (f_eval, actual, noise))
    k = G.shape[0] - 1
    first = st["first"]
    finite = xp.isfinite(f_eval)
    # gain ratio of the last proposed step (Madsen et al. eq. 3.14b)
    predicted = -(xp.dot(st["jtr"], st["z"]) + 0.5 * xp.dot(st["z"], st["jtj"] @ st["z"]))
    rho = actual / xp.where(predicted > 0, predicted, 1.0)
    accept = first | (finite & (actual > 0) & (predicted > 0))
    # MINPACK's ftol, relative and so independent of the scale of the residuals: the step
    # just taken and its prediction both changed the loss by less than ftol of it ...
    f_old = xp.where(first, f_eval, st["f"])
    f_scale = xp.where(f_old > 0, f_old, 1.0)
    f0 = xp.where(first, f_eval, st["f0"])
    rel = cfg["ftol"] * f_scale
    # ... or a crawl (a step that removes under a tenth of the loss) by less than ftol_start
    # of the start's loss (towards a bound, each step 1 % of a loss 1e-6 of where it began)
    # or than the loss's own rounding
    floor = xp.maximum(noise, cfg["ftol_start"] * xp.where(xp.isfinite(f0), f0, 0.0))
    crawl = xp.abs(actual) <= xp.minimum(floor, 0.1 * f_scale)
    small = ((xp.abs(actual) <= rel) & (predicted <= rel)) | (crawl & (predicted <= floor))
    flat_loss = ~first & finite & small & (rho <= 2)

    Gjj, Jr, rr = G[:k, :k], G[:k, k], G[k, k]
    norm2 = xp.diag(Gjj)
    live = norm2 > np.finfo(dt).tiny
    norm = xp.where(live, xp.sqrt(xp.where(live, norm2, 1.0)), 0.0)
    # Marquardt's scaling as in MINPACK: column norms that never decrease, floored at 1e-3
    # of the largest so that a nearly flat unknown (a sigmoid near its bound) is not
    # amplified into a wild step; an unknown the residual ignores gets no step
    s_old = st["scale"]
    kept = xp.where(s_old > 0, 1 / xp.where(s_old > 0, s_old, 1.0), 0.0)
    norm = xp.where(first, norm, xp.maximum(norm, kept))
    norm = xp.where(norm > 0, xp.maximum(norm, 1e-3 * xp.max(norm)), 0.0)
    new_scale = xp.where(norm > 0, 1 / xp.where(norm > 0, norm, 1.0), 0.0)

    def pick(a, b):
        return xp.where(accept, a, b)

    y = pick(st["y_eval"], st["y"])
    f = xp.where(accept, xp.where(finite, f_eval, np.inf), st["f"])
    jtj = pick(Gjj * xp.outer(new_scale, new_scale), st["jtj"])
    jtr = pick(Jr * new_scale, st["jtr"])
    scale = pick(new_scale, st["scale"])
    rr_acc = xp.where(accept, rr, st["rr"])
    mu_up = st["mu"] * xp.maximum(1 / 3, 1 - (2 * rho - 1) ** 3)
    mu = xp.where(first, st["mu"], xp.where(accept, mu_up, st["mu"] * st["nu"]))
    nu = xp.where(accept, 2.0, 2 * st["nu"])
    mu = xp.clip(mu, MIN_DAMPING * k * eps, 1 / eps)
    # Cholesky of J^T J + mu I. Where the images fix only a combination of unknowns, J^T J
    # is singular up to rounding and a small mu can leave it indefinite in float32: then
    # damp harder (x1e3, x1e6) rather than take no step, which would read as converged
    z, solved = xp.zeros_like(jtr), xp.asarray(False)
    for boost in (1.0, 1e3, 1e6):
        z_try = -solve(jtj + xp.minimum(mu * boost, 1 / eps) * xp.eye(k, dtype=dt), jtr)
        ok = xp.all(xp.isfinite(z_try)) & ~solved
        z = xp.where(ok, z_try, z)
        mu = xp.where(ok, xp.minimum(mu * boost, 1 / eps), mu)
        solved = solved | ok
    # a step box: one wild step would push a sigmoid/exp into saturation, where the
    # Jacobian vanishes and the solve stalls (seen on a dalmatian fit from the default)
    longest = xp.max(xp.abs(z * scale))
    z = z * xp.minimum(1.0, cfg["max_step"] / xp.where(longest > 0, longest, 1.0))
    delta = z * scale
    small_step = solved & xp.all(xp.abs(delta) <= cfg["atol"] + cfg["rtol"] * xp.abs(y))
    # MINPACK's gtol: the cosine between r and every column of J (scale-free)
    small_grad = xp.max(xp.abs(jtr)) <= cfg["gtol"] * xp.sqrt(xp.maximum(rr_acc, 0))
    terminate = ~first & (small_step | small_grad | (f == 0) | flat_loss)
    new = dict(
        y=y, y_eval=y + delta, f=f, jtj=jtj, jtr=jtr, scale=scale, z=z, mu=mu,
        nu=xp.asarray(nu, dt), first=xp.asarray(False), rr=rr_acc, f0=f0,
    )  # fmt: skip
    return new, accept, terminate
