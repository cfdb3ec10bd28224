"""Fitting dry and wet fur parameters to images.

``fit`` packs the chosen unknowns (``unknowns``: bounds by reparametrisation, ordered
fields kept in order), compiles the fit's programs with the data as arguments
(``_program``: the part of the shading that does not depend on the free unknowns is
computed once), runs a solver step by step (our LM on the normal equations of one pass per
step, or any optimistix solver on the residual), coarse to fine over an image pyramid if
asked, and reports what the images determine (``identifiability``), which unknowns sit on
a bound, and the memory it kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..model._gbuffer import GBuffer, Light
from ..model._params import WetDry
from ._identifiability import identify
from ._losses import (
    check_loss,
    pool_gbuffer,
    pool_images,
    pool_masks,
    pyramid_levels,
)
from ._losses import robust_scale as _robust_scale
from ._program import Options, Program
from ._residuals import SPACES, image_residual, stack_views, to_space  # noqa: F401  (re-exported)
from ._solvers import SOLVERS, LevenbergMarquardt  # noqa: F401  (SOLVERS: re-exported)
from ._solvers import solver as make_solver
from ._stepping import run_lm, run_steps
from ._unknowns import (
    CHANNELS,
    DEFAULT_FREE,
    LINEAR,
    bounds_plan,
    default_free,
    dnatural_du,
    field_of,
    is_linear,
    natural,
    on_bounds,
    start_values,
    to_params_checked,
    unconstrained,
    unknowns,
)

__all__ = ["DEFAULT_FREE", "FitResult", "fit", "fitted_inputs", "stack_views"]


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
    std_errors_sandwich: dict | None = None  # honest under model mismatch (tiles of pixels)
    on_bounds: dict = field(default_factory=dict)  # unknown -> "lower" | "upper" | "runaway"
    factors: dict = field(default_factory=dict)  # albedo/skin RGB and light factors
    memory: dict = field(default_factory=dict)  # bytes kept between steps
    prepare_s: float = 0.0  # the hoisted part, computed once
    levels: list = field(default_factory=list)  # per pyramid level: size, steps, loss
    options: dict = field(default_factory=dict)

    def report(self, truth: WetDry | None = None) -> dict:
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
            for k in self.std_errors:
                if k.startswith(("fu[", "light[")) or is_linear(k):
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


def _check(gbuffer, targets, fus, mask, fit_fu):
    targets = np.asarray(targets, np.float32)  # checks on the host: no XLA dispatch yet
    fus = np.asarray(fus, np.float32)
    hw = tuple(gbuffer.normal.shape[-2:])
    per_view = gbuffer.normal.ndim == 4  # one G-buffer per target: several views or cameras
    if targets.ndim != 4 or targets.shape[1:] != (3, *hw):
        raise ValueError(
            f"targets have shape {tuple(targets.shape)}; expected (n, 3, {hw[0]}, {hw[1]})"
        )
    n = targets.shape[0]
    if per_view and gbuffer.normal.shape[0] != n:
        raise ValueError(f"{gbuffer.normal.shape[0]} G-buffers for {n} targets")
    if fus.shape != (n,):
        raise ValueError(f"{n} targets but {fus.shape} wetness values")
    if not np.isfinite(targets).all():
        raise ValueError("a target image holds NaN or Inf pixels")
    m = np.asarray(gbuffer.mask, np.float32) if gbuffer.mask is not None else np.ones(hw)
    m = np.broadcast_to(m, (n, *hw)).copy()
    if mask is not None:  # the user's mask narrows the object's: (h, w) or (n, h, w)
        user = np.asarray(mask, np.float32)
        if user.shape not in (hw, (n, *hw)):
            raise ValueError(f"mask has shape {user.shape}; expected {hw} or {(n, *hw)}")
        m = m * user
    if float(m.sum()) == 0:
        raise ValueError("the mask is empty: no pixel to fit")
    fit_fu = [False] * n if fit_fu is None else [bool(v) for v in fit_fu]
    if len(fit_fu) != n:
        raise ValueError(f"fit_fu has {len(fit_fu)} entries for {n} targets")
    return targets, fus, m, fit_fu, per_view


def _lights(lights, n, per_view):
    lights = tuple(lights)
    if not lights:
        raise ValueError("fit: no lights")
    if per_view and jnp.ndim(lights[0].direction) == 1:  # one lighting for all views
        lights = tuple(
            jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), li)
            for li in lights
        )
    elif per_view and lights[0].direction.shape[0] != n:
        raise ValueError(f"{lights[0].direction.shape[0]} light sets for {n} targets")
    return lights


def fit(
    gbuffer: GBuffer,
    lights,
    targets,
    fus,
    start: WetDry,
    free=None,
    *,
    solver="lm",
    max_steps: int = 100,
    mask=None,
    progress=None,
    fit_fu=None,
    space: str | None = None,
    loss: str = "l2",
    robust_scale: float | None = None,
    blur: float = 0.0,
    pyramid: int = 1,
    target_kind: str = "render",
) -> FitResult:
    """Fit ``free`` unknowns to ``targets`` (``(n, 3, h, w)`` linear images at wetness ``fus``).

    All targets share the G-buffer and ``lights``, or each has its own (several views or
    lightings: ``gbuffer, lights = stack_views([gb1, gb2], [lights1, lights2])``); the
    residual is ``(image - target) * mask`` of every target; ``mask`` (``(h, w)``, or
    ``(n, h, w)``: one per target) narrows the G-buffer's own mask. ``free``: field names
    and keys (``unknowns.unknowns``: ``Kd``, ``wet.Kd``, ``albedo``, ``skin``, ``lights``,
    ``light[1]``); default ``unknowns.default_free(target_kind)``, where ``target_kind`` is
    ``render`` (a render of this model) or ``photo`` (anything else: frees the surface
    shadow, the albedo and skin colours and the wet-skin factor too). ``fit_fu[i]`` makes
    target ``i``'s wetness an unknown (from ``fus[i]``, inside (0, 1)). ``solver``: a name
    of ``SOLVERS`` or an optimistix solver instance; ``progress(step, max_steps, loss)``
    after every step.

    Losses: ``space`` linear RGB or ``lab`` (CIE L*a*b* / 100: 0.01 is one ΔE*ab; the
    default for ``target_kind="photo"``: on a strand reference it fits 2.7 blurred ΔE
    closer than linear RGB, see the README);
    ``loss`` ``l2``, ``huber`` or ``cauchy`` (IRLS inside LM; ``robust_scale`` in loss
    units, default from the start's residuals, ``_losses.robust_scale``); ``blur`` the
    sigma in pixels of a Gaussian applied to the masked residual; ``pyramid`` levels of
    2x2 pooling, solved coarse to fine (each level starts from the one before).

    With our LM in linear space the albedo and skin factors are solved in closed form at
    every trial point (variable projection); elsewhere they are ordinary unknowns.
    """
    check_loss(loss)
    if space is None:  # ΔE is what a photo fit is judged by; a render is matched exactly
        space = "lab" if target_kind == "photo" else "linear"
    if space not in SPACES:
        raise ValueError(f"unknown loss space {space!r}; choose from {', '.join(SPACES)}")
    if not (blur >= 0 and math.isfinite(blur)):
        raise ValueError(f"blur = {blur!r}: expected a sigma >= 0 in pixels")
    if int(pyramid) != pyramid or pyramid < 1:
        raise ValueError(f"pyramid = {pyramid!r}: expected a number of levels >= 1")
    targets, fus, m, fit_fu, per_view = _check(gbuffer, targets, fus, mask, fit_fu)
    n = targets.shape[0]
    lights = _lights(lights, n, per_view)
    free = default_free(target_kind) if free is None else tuple(free)
    opt = make_solver(solver)
    keys = unknowns(free, len(lights)) + [f"fu[{i}]" for i, on in enumerate(fit_fu) if on]
    ours = isinstance(opt, LevenbergMarquardt)
    keys_lin = [k for k in keys if is_linear(k)] if ours and space == "linear" else []
    keys_nl = [k for k in keys if k not in keys_lin]
    if not keys_nl:  # nothing but linear unknowns: solve them as ordinary ones
        keys_nl, keys_lin = keys, []
    plan = bounds_plan(keys_nl, start)
    nat = start_values(keys, start, fus)
    opts = Options(space, loss, float(blur))

    h, w = gbuffer.normal.shape[-2:]
    n_levels = pyramid_levels(h, w, int(pyramid))
    pyr = [(gbuffer, targets, m)]
    for _ in range(n_levels - 1):
        g, t, mm = pyr[-1]
        pyr.append((pool_gbuffer(g), pool_images(t), pool_masks(mm)))
    compile_s = prepare_s = run_s = 0.0
    history, levels, total_steps, delta = [], [], 0, robust_scale
    t_all = time.perf_counter()
    for level, (g, t, mm) in enumerate(reversed(pyr)):
        finest = level == n_levels - 1
        prog = Program(g, lights, n, start, keys_nl, keys_lin, plan, fit_fu, opts)
        t0 = time.perf_counter()
        state = prog.prepare(fus, t, mm)
        jax.block_until_ready(state)
        dt_prep = time.perf_counter() - t0 - prog.compile_times.get("prepare", 0.0)
        u = unconstrained({k: nat[k] for k in keys_nl}, plan)
        lin = {k: nat[k] for k in keys_lin}
        fus_a = jnp.asarray(fus, prog.acc)
        if loss != "l2" and robust_scale is None:  # from the start's residuals, each level
            out = prog.normal_equations(
                _u(u, prog), _u(lin, prog), state, _zeros_r(prog), fus_a, jnp.ones((), prog.acc)
            )
            r0 = np.asarray(out["r"])[:, :, : prog.h]
            delta = _robust_scale(r0, np.broadcast_to(mm[:, None] > 0, r0.shape), loss)
        d = 1.0 if delta is None else float(delta)
        before = sum(prog.compile_times.values())
        if ours:
            run = run_lm(
                opt,
                prog,
                state,
                u,
                lin,
                fus_a,
                d,
                max_steps=max_steps,
                progress=progress if finest else None,
            )
            y, lin_y, G, meat, ok, steps = (
                run.y,
                run.lin,
                run.gram,
                run.meat,
                run.converged,
                run.steps,
            )
            hist, c_s, r_s = run.history, run.compile_s, run.run_s
            message = (
                "converged"
                if ok
                else ("the solver reached max_steps" if run.finite else "the start is not finite")
            )
        else:
            args = (state, fus_a, jnp.asarray(d, prog.acc))
            srun = run_steps(
                opt,
                prog.residual_fn(),
                _u(u, prog),
                args,
                max_steps=max_steps,
                progress=progress if finest else None,
            )
            y = {k: np.float64(v) for k, v in jax.device_get(srun.y).items()}
            lin_y, steps, hist = {}, srun.steps, srun.history
            ok = bool(srun.result == optx.RESULTS.successful)
            message = "converged" if ok else str(optx.RESULTS[srun.result])
            c_s, r_s = srun.compile_s, srun.run_s
            G = meat = None
        nat.update(natural(y, plan))
        nat.update(lin_y)
        offset = history[-1][0] if history else 0.0
        history += [(offset + tt, v) for tt, v in (hist if not history else hist[1:])]
        total_steps += steps
        c_s += before  # the programs compiled before the solve (prepare, a first pass)
        compile_s, prepare_s, run_s = compile_s + c_s, prepare_s + dt_prep, run_s + r_s
        levels.append(
            {
                "size": [int(g.normal.shape[-1]), int(g.normal.shape[-2])],
                "steps": int(steps),
                "loss": hist[-1][1],
                "converged": bool(ok),
            }
        )
    if G is None:  # an optimistix solver: one pass at the solution for the standard errors
        t0 = time.perf_counter()
        out = prog.normal_equations(
            _u(y, prog), {}, state, _zeros_r(prog), fus_a, jnp.asarray(d, prog.acc), True
        )
        G = np.asarray(out["G"], np.float64)
        meat = np.asarray(out["meat"], np.float64)
        compile_s += time.perf_counter() - t0
    del t_all
    return _result(
        prog,
        state,
        keys_nl,
        keys_lin,
        plan,
        y,
        nat,
        G,
        meat,
        start,
        fus,
        fit_fu,
        ok,
        message,
        total_steps,
        compile_s,
        prepare_s,
        run_s,
        history,
        levels,
        m,
        dict(
            space=space,
            loss=loss,
            robust_scale=delta,
            blur=blur,
            pyramid=n_levels,
            target_kind=target_kind,
            solver=str(solver),
            free=list(free),
        ),
    )


def _u(d, prog):
    return {k: jnp.asarray(v, prog.acc) for k, v in d.items()}


def _zeros_r(prog):
    return jnp.zeros((prog.n, 3, prog.h_pad, prog.w), prog.dt)


def _result(
    prog,
    state,
    keys_nl,
    keys_lin,
    plan,
    y,
    nat,
    G,
    meat,
    start,
    fus,
    fit_fu,
    ok,
    message,
    steps,
    compile_s,
    prepare_s,
    run_s,
    history,
    levels,
    m,
    options,
):
    keys = keys_nl + keys_lin
    try:
        params = to_params_checked(nat, start)
    except ValueError as e:
        # an iterate past what float can represent: report it, keep the start
        message = f"the solution leaves the model ({e}); the reported parameters are the start"
        params, ok = start, False
    k = len(keys)
    JTJ, rr = G[:k, :k], float(G[k, k])
    D = np.eye(k)
    D[: len(keys_nl), : len(keys_nl)] = dnatural_du(y, plan)
    n_eff = int(3 * float(m.sum()))
    rel = 1e-8 if jnp.dtype(prog.acc) == jnp.float64 else 1e-5  # what the sums resolve
    se, corr, undetermined, se_sw = identify(JTJ, rr, n_eff, keys, D, meat, rel)
    start_nat = start_values(keys, start, fus)
    bounds = on_bounds(y, plan, start_nat)
    for kk in keys_lin:
        if nat[kk] <= 0:
            bounds[kk] = "lower"
    for kk, where in bounds.items():
        word = {"lower": "its lower bound", "upper": "its upper bound"}.get(where)
        undetermined.append(
            f"{kk} sits on {word} ({nat[kk]:.4g})"
            if word
            else f"{kk} ran away to {nat[kk]:.4g} (over 1000x its start's distance from its bound)"
        )
    factors = {
        g: [float(nat.get(f"{g}.{c}", 1.0)) for c in CHANNELS]
        for g in LINEAR
        if any(f"{g}.{c}" in nat for c in CHANNELS)
    }
    for kk in keys:
        if kk.startswith("light["):
            factors[kk] = float(nat[kk])
    fitted_fus = [float(nat[f"fu[{i}]"]) if on else float(fus[i]) for i, on in enumerate(fit_fu)]
    loss = history[-1][1] if history else float("nan")
    return FitResult(
        params,
        loss,
        int(steps),
        bool(ok),
        message,
        compile_s,
        run_s,
        se,
        corr,
        undetermined,
        history,
        fitted_fus,
        se_sw,
        bounds,
        factors,
        prog.memory(state),
        prepare_s,
        levels,
        options,
    )


def fitted_inputs(gbuffer: GBuffer, lights, result: FitResult):
    """The G-buffer and lights that render ``result`` with ``shade``: the albedo and skin
    colour times their fitted factors, the light colours times theirs."""
    f = result.factors
    alb = gbuffer.albedo
    skin = gbuffer.skin if gbuffer.skin is not None else alb
    a = jnp.asarray(f.get("albedo", (1.0, 1.0, 1.0)), alb.dtype)
    b = jnp.asarray(f.get("skin", (1.0, 1.0, 1.0)), alb.dtype)
    shape = (3,) + (1,) * (alb.ndim - 1)
    alb_f = alb * a.reshape(shape) if alb.ndim == 3 else alb * a[..., :, None, None]
    skin_f = skin * b.reshape(shape) if skin.ndim == 3 else skin * b[..., :, None, None]
    gb = GBuffer(
        gbuffer.normal,
        gbuffer.tangent,
        gbuffer.view,
        alb_f,
        gbuffer.mask,
        gbuffer.wetness,
        skin_f,
        gbuffer.tangent_map,
        gbuffer.drying,
    )
    out = []
    for i, li in enumerate(lights):
        s = f.get(f"light[{i}]", 1.0)
        out.append(Light(li.direction, jnp.asarray(li.color) * s))
    return gb, tuple(out)
