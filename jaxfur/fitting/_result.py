"""What a fit returns (``FitResult``) and the one wording of how a solve ended."""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ..model._params import WetDry
from ..scene._factors import ColourFactors
from ._identifiability import identify
from ._unknowns import (
    CHANNELS,
    LINEAR,
    Unknown,
    dnatural_du,
    natural,
    on_bounds,
    to_params_checked,
)


def outcome(converged: bool, out_of_steps: bool, detail: str | None = None) -> str:
    """How a solve ended, in words (every driver says it the same way).

    Arguments
    ---------
    converged
        The solver's stopping test was met.
    out_of_steps
        It ran to ``max_steps`` without meeting it.
    detail
        What went wrong otherwise (e.g. ``"the start is not finite"``).

    Returns
    -------
    ``"converged"``, ``"the solver reached max_steps"``, ``detail`` or ``"the solver failed
    (diverged or non-finite values)"``.
    """
    if converged:
        return "converged"
    if out_of_steps:
        return "the solver reached max_steps"
    return detail or "the solver failed (diverged or non-finite values)"


def leaves_model(error: str) -> str:
    """The message of a solution whose parameters ``FurParams`` refuses (``error``)."""
    return f"the solution leaves the model ({error}); the reported parameters are the start"


@dataclass
class FitResult:
    """One fit's outcome (``fit``, and each fit of ``fit_batch``).

    Arguments
    ---------
    params
        The fitted ``WetDry`` (the start if the solution left the model).
    loss
        The mean squared transformed residual (or the robust loss) at the end.
    steps, converged, message
        Solver steps, whether the stopping test was met, and ``outcome``'s words.
    compile_s, run_s, prepare_s
        Seconds waiting for the programs' compiles (or loads; those made on a thread
        alongside ``prepare``, ``_kept.compile_ahead``, count only as long as they were
        waited for), solving, and computing the hoisted part.
    std_errors, correlations, std_errors_sandwich
        By printed name (``dry.Kd``, ``fu[1]``, ``light[0]``, ...; ``"a~b"`` pairs); the
        sandwich's are honest under model mismatch.
    undetermined
        Sentences: what the images do not determine, unknowns on a bound.
    history
        ``(seconds, loss)``: the start, then every step.
    fus
        Each target's wetness, given or fitted.
    on_bounds
        Name -> ``"lower" | "upper" | "runaway"``.
    factors
        ``albedo`` / ``skin`` RGB factors and ``light[i]`` factors.
    memory
        Bytes kept between steps (the hoisted state).
    levels
        Per pyramid level: size, steps, loss, converged, and whether each program was
        compiled or loaded from the kept programs (``fitting._kept``).
    options
        The loss options and solver, as used.
    unknowns
        The ``Unknown``s (typed keys), in the order of ``std_errors``.
    """

    params: WetDry
    loss: float
    steps: int
    converged: bool
    message: str
    compile_s: float
    run_s: float
    std_errors: dict
    correlations: dict
    undetermined: list
    history: list = field(
        default_factory=list
    )  # (seconds since the first step, loss): the start, then every step
    fus: list = field(default_factory=list)  # the wetness of each target (given or fitted)
    std_errors_sandwich: dict | None = None  # honest under model mismatch (tiles of pixels)
    on_bounds: dict = field(default_factory=dict)  # unknown -> "lower" | "upper" | "runaway"
    factors: dict = field(default_factory=dict)  # albedo/skin RGB and light factors
    memory: dict = field(default_factory=dict)  # bytes kept between steps
    prepare_s: float = 0.0  # the hoisted part, computed once
    levels: list = field(default_factory=list)  # per pyramid level: size, steps, loss
    options: dict = field(default_factory=dict)
    unknowns: list = field(default_factory=list)  # the Unknowns (typed keys)

    def report(self, truth: WetDry | None = None) -> dict:
        """The JSON-able report (``report.json``).

        Arguments
        ---------
        truth
            The true parameters, if known: adds ``parameter_error`` per fitted field.

        Returns
        -------
        A dict of plain values, unknowns by their printed names.
        """
        out = {
            "loss": self.loss,
            "steps": self.steps,
            "converged": self.converged,
            "message": self.message,
            "compile_seconds": self.compile_s,
            "prepare_seconds": self.prepare_s,
            "run_seconds": self.run_s,
            "std_errors": self.std_errors,
            "std_errors_sandwich": self.std_errors_sandwich,
            "correlations": self.correlations,
            "undetermined": self.undetermined,
            "on_bounds": self.on_bounds,
            "params": self.params.to_dict(),
            "factors": self.factors,
            "fu": self.fus,
            "memory_bytes": self.memory,
            "levels": self.levels,
            "options": self.options,
            "history": [[round(t, 6), v] for t, v in self.history],  # (seconds, loss) per step
        }
        if truth is not None:
            err = {}
            for u in self.unknowns:
                if not u.is_param:
                    continue
                side = "wet" if u.side == "wet" else "dry"
                fit_v = float(getattr(getattr(self.params, side), u.field))
                true_v = float(getattr(getattr(truth, side), u.field))
                err[u.name] = {
                    "fit": fit_v,
                    "truth": true_v,
                    "abs_error": abs(fit_v - true_v),
                    "rel_error": abs(fit_v - true_v) / max(abs(true_v), 1e-12),
                }
            out["parameter_error"] = err
        return out


def result_of(problem, y, lin, G, meat, *, converged: bool, message: str, **run) -> FitResult:
    """``FitProblem.result``: the ``FitResult`` of ``problem`` at a solution (see there)."""
    y = {k: np.float64(v) for k, v in jax.device_get(y).items()}
    lin = {k: float(v) for k, v in jax.device_get(lin).items()}
    nat = {**problem.start_point, **natural(y, problem.plan), **lin}
    ok = bool(converged)
    try:
        params = to_params_checked(nat, problem.start)
    except ValueError as e:  # an iterate past what float can represent: keep the start
        message, params, ok = leaves_model(str(e)), problem.start, False
    names = [k.name for k in problem.unknowns]
    if G is None:
        se, corr, undetermined, se_sw = {}, {}, [], None
    else:
        k = len(names)
        D = np.eye(k)
        D[: len(problem.moved), : len(problem.moved)] = dnatural_du(y, problem.plan)
        rel = 1e-8 if jnp.dtype(problem.program.acc) == jnp.float64 else 1e-5  # the sums'
        se, corr, undetermined, se_sw = identify(
            G[:k, :k], float(G[k, k]), problem.n_eff, names, D, meat, rel
        )
    bounds = on_bounds(y, problem.plan, problem.origin)
    for kk in problem.projected:
        if nat[kk] <= 0:
            bounds[kk] = "lower"
    for kk, where in bounds.items():
        word = {"lower": "its lower bound", "upper": "its upper bound"}.get(where)
        undetermined.append(
            f"{kk.name} sits on {word} ({nat[kk]:.4g})"
            if word
            else f"{kk.name} ran away to {nat[kk]:.4g} (over 1000x its start's distance "
            "from its bound)"
        )
    factors = {
        g: [float(nat.get(Unknown.factor(g, c), 1.0)) for c in CHANNELS]
        for g in LINEAR
        if any(Unknown.factor(g, c) in nat for c in CHANNELS)
    }
    factors.update({kk.name: float(nat[kk]) for kk in problem.unknowns if kk.kind == "light"})
    fus = [
        float(nat[Unknown.fu(i)]) if on else float(problem.fus[i])
        for i, on in enumerate(problem.fit_fu)
    ]
    history = run["history"]
    return FitResult(
        params=params,
        loss=history[-1][1] if history else float("nan"),
        steps=int(run["steps"]),
        converged=ok,
        message=message,
        compile_s=run["compile_s"],
        run_s=run["run_s"],
        std_errors=se,
        correlations=corr,
        undetermined=undetermined,
        history=history,
        fus=fus,
        std_errors_sandwich=se_sw,
        on_bounds={kk.name: v for kk, v in bounds.items()},
        factors=factors,
        memory=problem.program.memory(problem.state),
        prepare_s=run.get("prepare_s", 0.0),
        levels=run.get("levels", []),
        options=run.get("options", {}),
        unknowns=list(problem.unknowns),
    )


def result_factors(result: FitResult, n_lights: int) -> ColourFactors | None:
    """A fit's colour factors as a parameter file carries them (``params.json``'s
    ``"factors"``).

    Arguments
    ---------
    result
        ``fit``'s result (its ``factors``: ``albedo``, ``skin`` and ``light[i]``).
    n_lights
        The scene's number of lights (``lights`` gives one factor each, 1 where not fitted).

    Returns
    -------
    The ``ColourFactors``, or ``None`` when the fit had no factor unknowns. A factor that
    is not finite (a failed solve: its message says so) reads as its start, 1, as the
    parameters of a solution that leaves the model read as the start.
    """
    f = result.factors
    if not f:
        return None
    names = [Unknown.light(i).name for i in range(n_lights)]

    def values(v):
        return None if v is None else tuple(x if np.isfinite(x) else 1.0 for x in v)

    return ColourFactors(
        albedo=values(f.get("albedo")),
        skin=values(f.get("skin")),
        lights=values([f.get(n, 1.0) for n in names]) if any(n in f for n in names) else None,
    )
