"""Variable projection's inner solve: the colour factors in closed form.

The hair albedo and skin colour factors enter the image linearly (``a ⊙ H + b ⊙ Q + S``);
given the per-channel normal equations of one primal pass (``Program.linear_solve_gram``),
``solve_linear`` finds them exactly, non-negative, at every trial point of LM.
"""

from __future__ import annotations

import itertools

import numpy as np

from ._unknowns import CHANNELS, LINEAR, Unknown


def solve_linear(G1, keys_lin, start: dict, ridge: float = 1e-10) -> dict:
    """The linear factors from the per-channel normal equations ``G1`` (``(3, m + 1, m + 1)``
    for ``[columns, r(0)]``, host): ``min |A a + r0|²`` with ``a >= 0`` per channel,
    exactly (every subset of the unknowns of a channel: at most two, albedo and skin), with
    a ridge of ``ridge`` times the largest diagonal towards ``start`` (keeps a factor the
    images do not see at its start).

    Arguments
    ---------
    G1
        ``(3, m + 1, m + 1)``: per channel, the normal equations of ``[columns, r(0)]``.
    keys_lin
        The linear ``Unknown``s (the columns' order).
    start
        ``{Unknown: value}``: what the ridge pulls towards (default 1).
    ridge
        Relative to the largest diagonal.

    Returns
    -------
    ``{Unknown: value}`` (>= 0).
    """
    G1 = np.asarray(G1, np.float64)
    groups = [g for g in LINEAR if Unknown.factor(g, "r") in keys_lin]
    out = {}
    for c, ch in enumerate(CHANNELS):
        idx = [keys_lin.index(Unknown.factor(g, ch)) for g in groups]
        m = len(idx)
        M = G1[c][np.ix_(idx, idx)]
        g = G1[c][idx, -1]
        x0 = np.array([start.get(Unknown.factor(gr, ch), 1.0) for gr in groups])
        lam = ridge * max(float(np.max(np.diag(M))), np.finfo(np.float64).tiny)
        Mr, rhs = M + lam * np.eye(m), -g + lam * x0
        best, best_f = np.zeros(m), np.inf
        for subset in _subsets(m):  # free components; the others sit at 0
            x = np.zeros(m)
            if subset:
                s = list(subset)
                try:
                    x[s] = np.linalg.solve(Mr[np.ix_(s, s)], rhs[s])
                except np.linalg.LinAlgError:
                    continue
            fval = 0.5 * x @ Mr @ x - rhs @ x
            if np.all(x >= 0) and fval < best_f:
                best, best_f = x, fval
        for j, gr in enumerate(groups):
            out[Unknown.factor(gr, ch)] = float(best[j])
    return out


def _subsets(m):
    return [s for r in range(m + 1) for s in itertools.combinations(range(m), r)]
