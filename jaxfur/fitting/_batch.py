"""Many independent fits (e.g. one per animal) as one batched, optionally sharded, solve."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ..model._gbuffer import GBuffer
from ..model._params import WetDry
from ._fit import FitResult
from ._identifiability import gram, identify, jacobian_fn
from ._residuals import image_residual, to_space
from ._solvers import solver as make_solver
from ._stepping import run_steps_batched
from ._unknowns import (
    DEFAULT_FREE,
    bounds_plan,
    dnatural_du,
    is_param,
    natural,
    start_values,
    to_params,
    to_params_checked,
    unconstrained,
    unknowns,
)


@dataclass
class BatchFitResult:
    params: list  # one WetDry per fit
    losses: np.ndarray
    steps: np.ndarray
    converged: np.ndarray
    compile_s: float
    run_s: float
    # one FitResult per fit (standard errors and correlations each; times: the whole batch)
    fits: list


def _message(ok: bool, out_of_steps: bool, valid: str | None) -> str:
    if valid is not None:
        return f"the solution leaves the model ({valid}); the reported parameters are the start"
    if ok:
        return "converged"
    return (
        "the solver reached max_steps"
        if out_of_steps
        else "the solver failed (diverged or non-finite values)"
    )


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
    progress=None,
) -> BatchFitResult:
    """Many independent fits (e.g. one per animal) as one batched solve.

    ``gbuffers`` has a leading batch axis on every plane (``(b, 3, h, w)``), ``targets`` is
    ``(b, n, 3, h, w)``, ``fus`` ``(b, n)``; ``lights`` are shared. With ``shard`` and
    several JAX devices the batch axis is split over them with ``jax.sharding`` (on CPUs:
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before JAX starts; on several
    GPUs or hosts, JAX's own distributed runtime). With ``uncertainty`` each fit also gets
    its standard errors and correlations (one Jacobian per fit, after the solve).
    ``space``: the loss space, as in ``fit``. The fits advance together, one compiled
    ``vmap``ped step per call (``stepping.run_steps_batched``); ``progress(step, max_steps,
    losses, n_done)`` after every step.
    """
    targets = jnp.asarray(targets, jnp.float32)
    fus = jnp.asarray(fus, jnp.float32)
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
    if gbuffers.normal.shape[-2:] != targets.shape[-2:]:
        raise ValueError(
            f"targets are {targets.shape[-1]}x{targets.shape[-2]} but the G-buffers "
            f"{gbuffers.normal.shape[-1]}x{gbuffers.normal.shape[-2]}"
        )
    if not bool(jnp.isfinite(targets).all()):
        raise ValueError("a target image holds NaN or Inf pixels")
    masks = gbuffers.mask.astype(jnp.float32)
    if bool((masks.reshape(b, -1).sum(1) == 0).any()):
        raise ValueError(
            f"fit {int(np.argmax(np.asarray(masks.reshape(b, -1).sum(1)) == 0))} has an empty "
            "mask: no pixel to fit"
        )
    lights = tuple(lights)
    keys = unknowns(free, len(lights))
    if not all(is_param(k) for k in keys):
        raise ValueError(
            f"fit_batch fits FurParams fields only; {[k for k in keys if not is_param(k)]} "
            "are not (use fit for albedo, skin and light factors)"
        )
    plan = bounds_plan(keys, start)
    y0 = {
        k: jnp.asarray(v, jnp.result_type(float))
        for k, v in unconstrained(start_values(keys, start), plan).items()
    }
    opt = make_solver(solver)

    def residual(y, args):
        gb, tg, fu = args
        wd = to_params(natural(y, plan, jnp), start)
        return image_residual(gb, wd, lights, tg, fu, gb.mask.astype(jnp.float32), space=space)

    args = (gbuffers, to_space(targets, space), fus)
    devices = jax.local_devices()  # this process's: with jax.distributed, each fits its share
    sharding = None
    if shard and len(devices) > 1:
        if b % len(devices):
            raise ValueError(
                f"fit_batch: batch of {b} fits is not divisible by {len(devices)} devices"
            )
        sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), P("batch"))
        args = jax.device_put(args, sharding)
    run = run_steps_batched(
        opt, residual, y0, args, max_steps=max_steps, progress=progress, sharding=sharding
    )
    y, compile_s, run_s, steps = run.y, run.compile_s, run.run_s, run.steps
    ok, out_of_steps = run.converged, ~run.converged & ~run.failed
    losses = run.history[-1][1]
    params, fits = [], []
    slice_ = lambda i: jax.tree_util.tree_map(lambda x: x[i], args)  # noqa: E731
    jac = jacobian_fn(residual, y0, slice_(0)) if uncertainty else None  # one compile for every fit
    for i in range(b):
        yi = {k: v[i] for k, v in y.items()}
        valid = None
        try:
            p = to_params_checked(natural({k: np.float64(v) for k, v in yi.items()}, plan), start)
        except ValueError as e:
            valid, p, yi = str(e), start, y0
        params.append(p)
        if uncertainty:
            JTJ, rr = gram(*jac(yi, slice_(i)), yi, keys)
            D = dnatural_du({k: np.float64(v) for k, v in yi.items()}, plan)
            n_eff = int(3 * float(masks[i].sum()) * targets.shape[1])
            se, corr, und, _ = identify(JTJ, rr, n_eff, keys, D)
        else:
            se, corr, und = {}, {}, []
        good = bool(ok[i]) and valid is None
        fits.append(
            FitResult(
                p,
                float(losses[i]),
                int(steps[i]),
                good,
                _message(bool(ok[i]), bool(out_of_steps[i]), valid),
                compile_s,
                run_s,
                se,
                corr,
                und,
                [(t, float(h[i])) for t, h in run.history[: steps[i] + 1]],
                [float(f) for f in fus[i]],
            )
        )
    return BatchFitResult(
        params,
        np.asarray(losses),
        np.asarray(steps),
        np.array([f.converged for f in fits]),
        compile_s,
        run_s,
        fits,
    )
