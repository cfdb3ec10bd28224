"""Fitting dry and wet fur parameters to images (optimistix least squares).

``fit`` packs the chosen fields into unknowns (``unknowns``), builds the residual of all
targets (``residuals``), runs a solver step by step (``solvers``, ``stepping``) and reports
what the images determine (``identifiability``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..model._gbuffer import GBuffer
from ..model._params import WetDry
from ._identifiability import gram, identify, jacobian_fn
from ._residuals import SPACES, image_residual, stack_views, to_space  # noqa: F401  (re-exported)
from ._solvers import SOLVERS  # noqa: F401  (SOLVERS: re-exported)
from ._solvers import solver as make_solver
from ._stepping import run_steps
from ._unknowns import DEFAULT_FREE, field_of, from_u, pack, to_u, unknowns, unpack, unpack_checked  # noqa: F401  (re-exported)


@dataclass
class FitResult:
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

    def report(self, truth: WetDry | None = None) -> dict:
        out = {
            "loss": self.loss,
            "steps": self.steps,
            "converged": self.converged,
            "message": self.message,
            "compile_seconds": self.compile_s,
            "run_seconds": self.run_s,
            "std_errors": self.std_errors,
            "correlations": self.correlations,
            "undetermined": self.undetermined,
            "params": self.params.to_dict(),
            "fu": self.fus,
            "history": [[round(t, 6), v] for t, v in self.history],  # (seconds, loss) per step
        }
        if truth is not None:
            err = {}
            for k in self.std_errors:
                if k.startswith("fu["):
                    continue
                side = "wet" if k.startswith("wet.") else "dry"
                fit_v = float(getattr(getattr(self.params, side), field_of(k)))
                true_v = float(getattr(getattr(truth, side), field_of(k)))
                err[k] = {
                    "fit": fit_v,
                    "truth": true_v,
                    "abs_error": abs(fit_v - true_v),
                    "rel_error": abs(fit_v - true_v) / max(abs(true_v), 1e-12),
                }
            out["parameter_error"] = err
        return out


def fit(
    gbuffer: GBuffer,
    lights,
    targets,
    fus,
    start: WetDry,
    free=DEFAULT_FREE,
    *,
    solver="lm",
    max_steps: int = 100,
    mask=None,
    progress=None,
    fit_fu=None,
    bake: bool = True,
    space: str = "linear",
) -> FitResult:
    """Fit ``free`` fields to ``targets`` (``(n, 3, h, w)`` linear images at wetness ``fus``).

    All targets share the G-buffer and ``lights``, or each has its own (several views or
    lightings: ``gbuffer, lights = stack_views([gb1, gb2], [lights1, lights2])``); the
    residual is ``(shade - target) * mask`` of every target, through ``vmap``; ``mask``
    (``(h, w)``, or ``(n, h, w)``: one per target) narrows the G-buffer's own mask.
    ``fit_fu[i]`` makes target ``i``'s wetness an unknown too (starting from ``fus[i]``,
    kept in (0, 1) by a sigmoid: a target that is exactly dry or soaked is better given
    than fitted, as the solver would chase the bound). ``solver`` is a name of
    ``SOLVERS`` or an optimistix solver instance. ``progress(step, max_steps, loss)`` is
    called after every step (one compiled step per call: ``stepping.run_steps``).

    ``bake`` (default) folds the G-buffer and targets into the compiled program as
    constants: XLA then precomputes what does not depend on the unknowns. LM steps run
    1.6× faster at 256² and 3.7× at 1024² (0.5 s instead of 1.9 s), Adam steps 1.3×, but
    compile time grows with the image (LM at 1024²: ~18 s instead of ~5 s).
    ``bake=False`` passes them as arguments: quick to compile, slow to run. ``space``:
    the residual in linear RGB (default) or in CIE L*a*b* / 100 (``lab``, see ``to_space``).
    """
    targets = np.asarray(
        targets, np.float32
    )  # checks on the host: no XLA dispatch before the solve
    fus = np.asarray(fus, np.float32)
    hw = tuple(gbuffer.normal.shape[-2:])
    per_view = gbuffer.normal.ndim == 4  # one G-buffer per target: several views or cameras
    if targets.ndim != 4 or targets.shape[1:] != (3, *hw):
        raise ValueError(
            f"targets have shape {tuple(targets.shape)}; expected (n, 3, {hw[0]}, {hw[1]})"
        )
    if per_view and gbuffer.normal.shape[0] != targets.shape[0]:
        raise ValueError(f"{gbuffer.normal.shape[0]} G-buffers for {targets.shape[0]} targets")
    if fus.shape != (targets.shape[0],):
        raise ValueError(f"{targets.shape[0]} targets but {fus.shape} wetness values")
    if not np.isfinite(targets).all():
        raise ValueError("a target image holds NaN or Inf pixels")
    m = np.asarray(gbuffer.mask, np.float32)  # (h, w), or (n, h, w) with several views
    if (
        mask is not None
    ):  # the user's mask narrows the object's: (h, w) for all targets, or (n, h, w)
        user = np.asarray(mask, np.float32)
        if user.shape not in (hw, (targets.shape[0], *hw)):
            raise ValueError(
                f"mask has shape {user.shape}; expected {hw} or {(targets.shape[0], *hw)}"
            )
        m = m * user  # broadcasts (h, w) against (n, h, w) either way
    if float(m.sum()) == 0:
        raise ValueError("the mask is empty: no pixel to fit")
    fit_fu = [False] * targets.shape[0] if fit_fu is None else [bool(v) for v in fit_fu]
    if len(fit_fu) != targets.shape[0]:
        raise ValueError(f"fit_fu has {len(fit_fu)} entries for {targets.shape[0]} targets")
    keys = unknowns(free) + [f"fu[{i}]" for i, on in enumerate(fit_fu) if on]
    lights = tuple(lights)
    if per_view and lights and jnp.ndim(lights[0].direction) == 1:  # one lighting for all views
        n = targets.shape[0]
        lights = tuple(
            jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), li)
            for li in lights
        )
    elif per_view and lights and lights[0].direction.shape[0] != targets.shape[0]:
        raise ValueError(
            f"{lights[0].direction.shape[0]} light sets for {targets.shape[0]} targets"
        )
    y0 = pack(start, [k for k in keys if not k.startswith("fu[")])
    for i, on in enumerate(fit_fu):
        if on:
            y0[f"fu[{i}]"] = jnp.asarray(to_u("fu[", fus[i]), jnp.result_type(float))
    n_res = targets.size

    def target_fus(y, given):
        return jnp.stack(
            [
                from_u("fu[", y[f"fu[{i}]"]).astype(given.dtype) if on else given[i]
                for i, on in enumerate(fit_fu)
            ]
        )

    data = (gbuffer, jnp.asarray(to_space(targets, space)), jnp.asarray(fus), jnp.asarray(m))
    args = None if bake else data  # baked: the residual closes over the data

    def residual(y, a):
        gb, tg, fu, mm = data if bake else a
        return image_residual(
            gb, unpack(y, start), lights, tg, target_fus(y, fu), mm, per_view, space
        )

    t0 = time.perf_counter()
    jac = jacobian_fn(residual, y0, args)  # the solve's Jacobian (our LM), the standard errors'
    jac_s = time.perf_counter() - t0
    run = run_steps(
        make_solver(solver),
        residual,
        y0,
        args,
        max_steps=max_steps,
        progress=progress,
        jacobian=jac,
    )
    y, result, num_steps, run_s, history = run.y, run.result, run.steps, run.run_s, run.history
    compile_s = run.compile_s + jac_s
    ok = bool(result == optx.RESULTS.successful)
    message = "converged" if ok else str(optx.RESULTS[result])
    try:
        params = unpack_checked(y, start)
    except ValueError as e:
        # the iterate diverged past what float can represent: report it, keep the start
        message = f"the solution leaves the model ({e}); the reported parameters are the start"
        params, ok, y = start, False, y0
    JTJ, rr = gram(*jac(y), y, keys)
    loss = rr / n_res
    se, corr, undetermined = identify(
        JTJ, rr, int(3 * float(m.sum()) * (1 if m.ndim == 3 else targets.shape[0])), y, keys, start
    )
    fitted_fus = [
        float(from_u("fu[", np.float64(y[f"fu[{i}]"]), np)) if on else float(fus[i])
        for i, on in enumerate(fit_fu)
    ]
    return FitResult(
        params,
        loss,
        int(num_steps),
        ok,
        message,
        compile_s,
        run_s,
        se,
        corr,
        undetermined,
        history,
        fitted_fus,
    )
