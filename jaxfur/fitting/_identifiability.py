"""What the images determine: standard errors, correlations and the combinations of
unknowns a fit cannot separate, from ``JᵀJ`` at the solution."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree


def jacobian_fn(residual, y0, args):
    """The residual and its forward-mode Jacobian as one program, compiled ahead of time.

    Arguments
    ---------
    residual
        ``residual(y, args)``: a pytree of residuals.
    y0
        A point (a dict of scalars) shaped like those the function will be called at.
    args
        Arguments shaped like those it will be called with (the default ``a``).

    Returns
    -------
    ``(y, a=args) -> (J, r)``: ``J`` of shape ``r.shape + (k,)``, unknowns in
    ``ravel_pytree`` order.
    """
    from ._solvers import LevenbergMarquardt  # (optimistix: not on the default fit's path)

    flat0, _ = ravel_pytree(y0)
    compiled = (
        jax.jit(
            lambda y, a: LevenbergMarquardt.evaluate(lambda q, b: (residual(q, b), None), y, a)[:2]
        )
        .lower(y0, args)
        .compile()
    )
    dt = flat0.dtype
    return lambda y, a=args: compiled({k: jnp.asarray(v, dt) for k, v in y.items()}, a)


def identify(JTJ, rr: float, n: int, keys, D, meat=None, rel: float = 1e-8):
    """Standard errors, correlations and what the images do not determine.

    Gauss-Newton: ``sigma² (JᵀJ)⁻¹`` with ``sigma² = |r|² / (n - k)``, mapped to natural
    units by ``D``; with ``meat`` also the sandwich ``(JᵀJ)⁻¹ meat (JᵀJ)⁻¹``, honest under
    model mismatch and spatially correlated residuals (tiles of pixels are the independent
    units). An unknown that moves along a direction of ``JᵀJ`` whose eigenvalue counts as
    zero gets an infinite standard error: the images do not determine it.

    Arguments
    ---------
    JTJ
        ``JᵀJ`` (``k x k``) in the solver's coordinates, rows in ``keys`` order.
    rr
        ``|r|²`` at the solution.
    n
        The number of residuals that see the unknowns.
    keys
        The unknowns' printed names.
    D
        ``d natural / d coordinates`` (``k x k``: the ordered bounds couple unknowns,
        ``l = rb + exp(u)``).
    meat
        ``sum_tiles (Jᵀψ)(Jᵀψ)ᵀ`` for the sandwich, or ``None``.
    rel
        Eigenvalues of the scaled ``JᵀJ`` below ``rel`` of the largest count as zero
        (1e-8 for sums in float64; a float32 ``JᵀJ`` resolves only ~1e-5).

    Returns
    -------
    ``(se, corr, undetermined, se_sandwich)``: standard errors by name, correlations by
    ``"a~b"``, sentences, and the sandwich's standard errors (``None`` without ``meat``).
    """
    k = len(keys)
    JTJ = np.asarray(JTJ, np.float64)
    sigma2 = rr / max(n - k, 1)
    inv = np.linalg.pinv(JTJ, rcond=1e-10)
    cov_u = sigma2 * inv
    D = np.asarray(D, np.float64)
    cov = D @ cov_u @ D.T
    # a variance the pseudo-inverse left at or below 0 (JᵀJ indefinite by rounding along a
    # direction the unknown is only partly in) is no determination: infinite, not 0
    se = _root(np.diag(cov))
    null = _in_null(JTJ, rel)
    for i in range(k):  # natural unknown i moves along a null direction of the coordinates
        row = np.abs(D[i])
        if any(row[j] > 1e-12 * row.max() for j in null):
            se[i] = np.inf
    se_sw = None
    if meat is not None:
        cov_sw = D @ (inv @ np.asarray(meat, np.float64) @ inv) @ D.T
        sw = _root(np.diag(cov_sw))
        se_sw = {kk: float(np.inf if np.isinf(g) else s) for kk, s, g in zip(keys, sw, se)}
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    # along a null direction the pseudo-inverse's covariance is close to rounding: its
    # correlations can leave [-1, 1] by that much (-1.097 seen in float32)
    c = np.clip(c, -1.0, 1.0)
    eig = np.linalg.eigvalsh(JTJ) if k else np.zeros(0)
    undetermined = []
    flat = np.diag(JTJ) <= 1e-12 * max(np.diag(JTJ).max(), 1e-300) if k else np.zeros(0, bool)
    for kk in np.array(keys)[flat]:
        undetermined.append(
            f"{kk} does not change the images here (it sits on a bound of its range, or "
            "the scene does not use it)"
        )
    if k and eig.max() > 0 and eig.min() < rel * eig.max():
        cond = eig.max() / eig.min() if eig.min() > 1e-16 * eig.max() else None
        what = f"condition {cond:.1e}" if cond else "singular to rounding"
        undetermined.append(f"J^T J is near singular ({what}): some combination is not determined")
    undetermined += null_combinations(JTJ, keys, flat, rel)
    for i in range(k):
        for j in range(i + 1, k):
            if np.isfinite(c[i, j]) and abs(c[i, j]) > 0.98:
                undetermined.append(
                    f"{keys[i]} and {keys[j]} (correlation {c[i, j]:+.3f}): only a "
                    "combination is determined"
                )
    return (
        {kk: float(s) for kk, s in zip(keys, se)},
        {
            f"{keys[i]}~{keys[j]}": float(c[i, j])
            for i in range(k)
            for j in range(i + 1, k)
            if np.isfinite(c[i, j])
        },
        undetermined,
        se_sw,
    )


def _root(var) -> np.ndarray:
    """Standard errors from variances: infinite where a variance is not positive."""
    var = np.asarray(var, np.float64)
    return np.where(var > 0, np.sqrt(np.where(var > 0, var, 1.0)), np.inf)


def _in_null(JTJ, rel: float) -> list[int]:
    """Indices of the unknowns with weight >= 0.1 in a direction of the scaled ``JᵀJ``
    whose eigenvalue is below ``rel`` of the largest (or with no effect at all)."""
    d = np.sqrt(np.maximum(np.diag(JTJ), 0))
    if not len(d) or d.max() == 0:
        return list(range(len(d)))
    live = d > 1e-6 * d.max()
    out = [i for i in range(len(d)) if not live[i]]
    if live.sum():
        C = JTJ[np.ix_(live, live)] / np.outer(d[live], d[live])
        w, V = np.linalg.eigh(C)
        idx = np.flatnonzero(live)
        for lam, v in zip(w, V.T):
            if lam < rel * w.max():
                out += [int(idx[j]) for j in np.flatnonzero(np.abs(v) >= 0.1)]
    return sorted(set(out))


def null_combinations(JTJ, keys, flat, rel: float = 1e-8) -> list[str]:
    """The directions the images do not see, in words: eigenvectors of the correlation-
    scaled ``JᵀJ`` (unknowns in their unconstrained coordinates: log for positive fields)
    with eigenvalue below ``rel`` of the largest, listing the unknowns that move along them.
    Pairs are left to the correlation test; an unknown with no effect at all is named apart.

    Arguments
    ---------
    JTJ
        ``JᵀJ`` (``k x k``).
    keys
        The unknowns' printed names.
    flat
        ``(k,)`` bool: the unknowns with no effect at all (left out).
    rel
        The relative eigenvalue below which a direction is not seen.

    Returns
    -------
    One sentence per unseen combination of three or more unknowns.
    """
    live = ~flat
    if live.sum() < 3:
        return []
    d = np.sqrt(np.diag(JTJ)[live])
    C = JTJ[np.ix_(live, live)] / np.outer(d, d)
    w, V = np.linalg.eigh(C)
    names = np.array(keys)[live]
    out = []
    for lam, v in zip(w, V.T):
        if lam >= rel * w.max():
            break
        big = np.abs(v) >= 0.1 * np.abs(v).max()
        if big.sum() <= 2:
            continue
        v = v * np.sign(v[np.argmax(np.abs(v))])
        terms = " ".join(
            f"{c:+.2f}·{n}" for c, n in sorted(zip(v[big], names[big]), key=lambda t: -abs(t[0]))
        )
        out.append(
            f"the combination {terms} does not change the images (unconstrained coordinates; "
            f"eigenvalue {lam:.1e} of the scaled J^T J)"
        )
    return out
