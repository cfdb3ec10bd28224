"""Many independent fits (e.g. one per animal) as one batched, optionally sharded, solve."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np

from ..model._gbuffer import GBuffer
from ..model._params import WetDry
from ._checks import batch_sharding
from ._problem import FitProblem
from ._result import outcome
from ._run_lm import Progress
from ._unknowns import DEFAULT_FREE, FreeSetError, unknowns


@dataclass
class BatchFitResult:
    """The fits of a batch.

    Arguments
    ---------
    params
        One ``WetDry`` per fit.
    losses, steps, converged
        ``(b,)`` arrays.
    compile_s, run_s
        Seconds, the whole batch.
    fits
        One ``FitResult`` per fit (standard errors and correlations each; times: the whole
        batch's).
    """

    params: list  # one WetDry per fit
    losses: np.ndarray
    steps: np.ndarray
    converged: np.ndarray
    compile_s: float
    run_s: float
    # one FitResult per fit (standard errors and correlations each; times: the whole batch)
    fits: list


def fit_batch(
    gbuffers: GBuffer,
    lights,
    targets,
    fus,
    start: WetDry,
    free=DEFAULT_FREE,
    *,
    solver="lm",
    max_steps: int = 100,
    shard: bool = True,
    uncertainty: bool = True,
    space: str = "linear",
    progress: Progress | None = None,
) -> BatchFitResult:
    """Many independent fits (e.g. one per animal) as one batched solve.

    Every fit is a ``FitProblem`` of one structure (the first fit's, ``with_data`` for the
    others: one compile for all); the fits advance together, one compiled ``vmap``ped
    solver step per call (``stepping.run_steps_batched``) on ``FitProblem.residual``. A fit
    that has stopped is frozen while the others go on.

    Arguments
    ---------
    gbuffers
        A leading batch axis on every plane (``(b, 3, h, w)``): one view per fit.
    lights
        ``Light``s, shared by every fit.
    targets
        ``(b, n, 3, h, w)`` linear images.
    fus
        ``(b, n)`` wetness of each target.
    start
        The start parameters, shared.
    free
        Field names (``unknowns.unknowns``): ``FurParams`` fields only.
    solver
        A name of ``SOLVERS`` or an optimistix solver instance.
    max_steps
        Solver steps at most.
    shard
        With several JAX devices, split the batch axis over them with ``jax.sharding``
        (on CPUs: ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before JAX
        starts; on several GPUs or hosts, JAX's own distributed runtime).
    uncertainty
        Also each fit's standard errors and correlations (one pass at its solution).
    space
        The loss space, as in ``fit``.
    progress
        ``progress(step, max_steps, losses, n_done)`` after every step, as ``fit``'s:
        ``losses`` a ``(b,)`` array (one per fit), ``n_done`` the fits that have stopped.

    Returns
    -------
    A ``BatchFitResult``. Bad input raises ``ValueError`` (naming the fit) before solving.
    """
    targets = np.asarray(targets, np.float32)
    fus = np.asarray(fus, np.float32)
    b = targets.shape[0]
    if targets.ndim != 5 or fus.shape != targets.shape[:2]:
        raise ValueError(
            f"targets {tuple(targets.shape)} and fus {tuple(fus.shape)}: expected (b, n, 3, h, w) "
            "and (b, n)"
        )
    if gbuffers.normal.ndim != 4 or gbuffers.normal.shape[0] != b:
        raise ValueError(
            f"gbuffers need a leading batch axis of {b}, got normal of shape "
            f"{tuple(gbuffers.normal.shape)}"
        )
    lights = tuple(lights)
    other = [k.name for k in unknowns(free, len(lights)) if not k.is_param]
    if other:
        raise ValueError(
            f"fit_batch fits FurParams fields only; {other} are not (use fit for albedo, skin "
            "and light factors)"
        )
    batch_sharding(b, shard)  # the batch splits over the devices (checked before any work)
    # optimistix (through the solvers) only here, not on import: ``jaxfur fit`` never needs it
    from ._solvers import solver as make_solver
    from ._stepping import run_steps_batched

    opt = make_solver(solver)
    problems = []
    for i in range(b):
        gb = jax.tree_util.tree_map(lambda x, i=i: x[i], gbuffers)
        try:
            if not problems:
                p = FitProblem.make(gb, lights, targets[i], fus[i], start, free, space=space)
            else:
                p = problems[0].with_data(gb, targets[i], fus[i])
        except FreeSetError:
            raise
        except ValueError as e:  # the fit's data: name it
            raise ValueError(f"fit {i}: {e}") from None
        problems.append(p)
    first = problems[0]
    args, sharding = FitProblem.stack(problems, shard)
    run = run_steps_batched(
        opt,
        first.residual,
        first.y0,
        args,
        max_steps=max_steps,
        progress=progress,
        sharding=sharding,
    )
    y, steps = run.y, run.steps
    out_of_steps = ~run.converged & ~run.failed
    losses = run.history[-1][1]
    fits = []
    for i, p in enumerate(problems):
        yi = {k: np.float64(v[i]) for k, v in jax.device_get(y).items()}
        G, meat = p.normal_equations(yi) if uncertainty else (None, None)
        fits.append(
            p.result(
                yi,
                {},
                G,
                meat,
                converged=bool(run.converged[i]),
                message=outcome(bool(run.converged[i]), bool(out_of_steps[i])),
                steps=int(steps[i]),
                compile_s=run.compile_s,
                run_s=run.run_s,
                history=[(t, float(h[i])) for t, h in run.history[: steps[i] + 1]],
            )
        )
    return BatchFitResult(
        [f.params for f in fits],
        np.asarray(losses),
        np.asarray(steps),
        np.array([f.converged for f in fits]),
        run.compile_s,
        run.run_s,
        fits,
    )
