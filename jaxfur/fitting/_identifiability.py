"""What the images determine: standard errors, correlations and the combinations of
unknowns a fit cannot separate, from ``JᵀJ`` at the solution."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ._solvers import LevenbergMarquardt
from ._unknowns import dtheta_du, field_of, from_u, unpack


def jacobian_fn(residual, y0, args):
    """``(y, a=args) -> (J, r)``: the residual and its forward-mode Jacobian (unknowns in
    ``ravel_pytree`` order), compiled ahead of time for arguments shaped like ``args``."""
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


def gram(J, r, y, keys):
    """``JᵀJ`` (rows and columns in the order of ``keys``) and ``|r|²``, in float64."""
    names = list(y)
    flat_order = [
        names[int(i)]
        for i in np.asarray(ravel_pytree({k: float(i) for i, k in enumerate(names)})[0])
    ]
    idx = [flat_order.index(k) for k in keys]
    J = np.asarray(J, np.float64).reshape(-1, J.shape[-1])[:, idx]
    r = np.asarray(r, np.float64).reshape(-1)
    return J.T @ J, float(r @ r)


def identify(JTJ, rr: float, n: int, y, keys, start):
    """Standard errors and correlations (natural units) from ``JᵀJ`` in the unconstrained
    coordinates, ``|r|²`` and the number ``n`` of residuals that see the unknowns."""
    k = len(keys)
    sigma2 = rr / max(n - k, 1)
    cov_u = sigma2 * np.linalg.pinv(JTJ, rcond=1e-10)
    wd = unpack(y, start, np)
    theta = np.array(
        [
            float(from_u("fu[", np.float64(y[kk]), np))
            if kk.startswith("fu[")
            else float(getattr(wd.wet if kk.startswith("wet.") else wd.dry, field_of(kk)))
            for kk in keys
        ]
    )
    D = np.array([float(dtheta_du(field_of(kk), t)) for kk, t in zip(keys, theta)])
    cov = cov_u * np.outer(D, D)
    se = np.sqrt(np.maximum(np.diag(cov), 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov_u / np.sqrt(np.outer(np.diag(cov_u), np.diag(cov_u)))
    eig = np.linalg.eigvalsh(JTJ)
    undetermined = []
    flat = np.diag(JTJ) <= 1e-12 * max(np.diag(JTJ).max(), 1e-300)
    for kk in np.array(keys)[flat]:
        undetermined.append(
            f"{kk} does not change the images here (it sits on a bound of its range, or the scene "
            "does not use it)"
        )
    if eig.max() > 0 and eig.min() < 1e-8 * eig.max():
        undetermined.append(
            f"J^T J is near singular (condition {eig.max() / max(eig.min(), 1e-300):.1e}): some "
            "combination is not determined"
        )
    undetermined += null_combinations(JTJ, keys, flat)
    for i in range(k):
        for j in range(i + 1, k):
            if np.isfinite(c[i, j]) and abs(c[i, j]) > 0.98:
                undetermined.append(
                    f"{keys[i]} and {keys[j]} (correlation {c[i, j]:+.3f}): "
                    "only a combination is determined"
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
    )


def null_combinations(JTJ, keys, flat, rel: float = 1e-8) -> list[str]:
    """The directions the images do not see, in words: eigenvectors of the correlation-
    scaled ``JᵀJ`` (unknowns in their unconstrained coordinates: log for positive fields)
    with eigenvalue below ``rel`` of the largest, listing the unknowns that move along them.
    Pairs are left to the correlation test; an unknown with no effect at all is named apart."""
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
