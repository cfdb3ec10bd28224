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

import dataclasses
import time

import jax
import numpy as np

from ..model._gbuffer import GBuffer
from ..model._params import WetDry
from ..scene._factors import factor_gbuffer
from ._kept import keeping
from ._lm import FTOL, PHOTO_FTOL, Settings
from ._losses import default_pool
from ._prior import PriorTerm, prior_of
from ._problem import FitProblem
from ._residuals import SPACES, image_residual, stack_views  # noqa: F401  (re-exported)
from ._result import FitResult, outcome, result_factors
from ._run_lm import run_lm
from ._texture import photo_defaults, second_targets
from ._unknowns import DEFAULT_FREE

__all__ = [
    "DEFAULT_FREE",
    "FitResult",
    "compile_fit",
    "fit",
    "fitted_inputs",
    "result_factors",
    "stack_views",
]


def _solver_of(solver, target_kind: str):
    """``(opt, lm)``: the solver ``fit`` runs, and its LM settings (``None``: not an LM)."""
    if isinstance(solver, str) and solver == "lm":
        # the named default, our LM from the host: no optimistix to import; a photo fit
        # stops at PHOTO_FTOL
        opt = Settings(ftol=PHOTO_FTOL if target_kind == "photo" else FTOL)
        return opt, opt
    from ._solvers import LevenbergMarquardt
    from ._solvers import solver as make_solver

    opt = make_solver(solver)
    return opt, (opt if isinstance(opt, LevenbergMarquardt) else None)


def _problem_of(gbuffer, lights, targets, fus, start, free, solver, target_kind, **options):
    """``(opt, lm, problem)``: ``_solver_of``'s and the ``FitProblem`` ``fit`` solves (one
    construction for ``fit`` and ``compile_fit``, so that the programs compiled ahead are
    the ones the fit asks for); ``options``: ``FitProblem.make``'s loss and data options."""
    opt, lm = _solver_of(solver, target_kind)
    problem = FitProblem.make(
        gbuffer,
        lights,
        targets,
        fus,
        start,
        free,
        target_kind=target_kind,
        project_linear=lm is not None,
        **options,
    )
    return opt, lm, problem


def compile_fit(
    gbuffer: GBuffer,
    lights,
    targets,
    fus,
    start: WetDry,
    free=None,
    *,
    solver="lm",
    mask=None,
    fit_fu=None,
    space: str | None = None,
    loss: str | None = None,
    robust_scale: float | None = None,
    blur: float = 0.0,
    pool: int | None = None,
    texture_sigma: float | None = None,
    target_kind: str = "render",
) -> None:
    """Start compiling, on threads, the programs a ``fit`` with the same arguments runs at
    its finest level (``prepare``, the pass, the linear solve), from data of the same
    layout: their values are not read (``render.placeholder_gbuffer`` and zero targets
    will do), so the compile can run while the real data are made. Only inside
    ``keeping_programs`` (the command line), where the later ``fit`` gets these programs,
    waiting for those still being made; elsewhere it does nothing.

    Arguments
    ---------
    gbuffer, lights, targets, fus, start, free, solver, mask, fit_fu, space, loss,
    robust_scale, blur, pool, texture_sigma, target_kind
        As ``fit``'s (``texture_sigma``'s two passes share one set of programs), of the
        same shapes, maps and values where they are not data (the
        lights, wetness, start and options: a program is shared only where it is the same
        program).

    Returns
    -------
    ``None``; bad arguments raise as ``fit``'s would.
    """
    if not keeping():
        return
    loss, _ = photo_defaults(loss, texture_sigma, space, target_kind)
    pool = default_pool(pool, blur, target_kind)
    _, _, problem = _problem_of(
        gbuffer,
        lights,
        targets,
        fus,
        start,
        free,
        solver,
        target_kind,
        mask=mask,
        fit_fu=fit_fu,
        space=space,
        loss=loss,
        robust_scale=robust_scale,
        blur=blur,
        pool=pool,
    )
    problem.program.compile_everything_ahead(problem.fus, problem.targets, problem.masks)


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
    loss: str | None = None,
    robust_scale: float | None = None,
    blur: float = 0.0,
    pool: int | None = None,
    texture_sigma: float | None = None,
    pyramid: int = 1,
    target_kind: str = "render",
    prior=None,
) -> FitResult:
    """Fit ``free`` unknowns to ``targets`` (linear images at wetness ``fus``).

    All targets share the G-buffer and ``lights``, or each has its own (several views or
    lightings: ``gbuffer, lights = stack_views([gb1, gb2], [lights1, lights2])``); the
    residual is ``(image - target) * mask`` of every target (``FitProblem.residual``).

    With our LM in linear space the albedo and skin factors are solved in closed form at
    every trial point (variable projection); elsewhere they are ordinary unknowns.

    Arguments
    ---------
    gbuffer
        One view, or one per target (a leading target axis on every plane).
    lights
        ``Light``s, shared or stacked per target like the G-buffer.
    targets
        ``(n, 3, h, w)`` linear images.
    fus
        ``(n,)`` wetness of each target (the start where ``fit_fu`` fits it).
    start
        The start parameters (``WetDry``); the fields not free keep theirs.
    free
        Field names and keys (``unknowns.unknowns``: ``Kd``, ``wet.Kd``, ``albedo``,
        ``skin``, ``lights``, ``light[1]``); default ``unknowns.default_free(target_kind)``.
    solver
        A name of ``SOLVERS`` or an optimistix solver instance.
    max_steps
        Solver steps at most (per pyramid level).
    mask
        ``(h, w)``, or ``(n, h, w)`` (one per target): narrows the G-buffer's own mask.
    progress
        ``progress(step, max_steps, losses, n_done)`` after every step of the finest level:
        ``losses`` a ``(1,)`` array (the loss), ``n_done`` 1 once the fit has stopped, else
        0 (``fit_batch`` calls it alike, one loss per fit). With the texture's two solves
        (``texture_sigma``) one count runs through both: the second goes on from the
        first's last step, to at most its steps plus ``max_steps``; ``n_done`` is 1 at the
        end of each solve.
    fit_fu
        ``fit_fu[i]`` makes target ``i``'s wetness an unknown (from ``fus[i]``, in (0, 1)).
    space
        ``linear`` RGB or ``lab`` (CIE L*a*b* / 100: 0.01 is one ΔE*ab; the default for
        ``target_kind="photo"``: on a strand reference it fits 2.7 blurred ΔE closer than
        linear RGB, see the README).
    loss
        ``l2``, ``huber`` or ``cauchy`` (IRLS inside LM); default (``None``) ``huber`` for
        ``target_kind="photo"``, else ``l2`` (``photo_defaults``).
    robust_scale
        The robust loss's scale in loss units; default from the start's residuals
        (``_losses.robust_scale``).
    blur
        The sigma in pixels of a Gaussian applied to the masked residual.
    pool
        The side (1, 2, 4 or 8 pixels) of the square blocks whose mean residual the loss
        compares, instead of single pixels (``_losses.pooled``; not with ``blur``); default
        (``None``) ``PHOTO_POOL_PX`` (8) for ``target_kind="photo"`` without ``blur``, else 1.
    texture_sigma
        With ``space="lab"``: the scale in pixels of a texture the targets hold and the
        model does not draw (strands, glints). Compared pixel by pixel in CIELAB such a
        texture pulls the fit darker than its local mean colour; with ``texture_sigma`` the
        fit solves twice, the second time against targets given back the texture's part of
        that gap (``_texture``), and meets the CIELAB of their local mean colour where the
        texture is. 0: one solve, the pixels' own CIELAB. Default (``None``):
        ``PHOTO_TEXTURE_PX`` for ``target_kind="photo"`` in the lab space, else 0.
    pyramid
        Levels of 2x2 pooling, solved coarse to fine (each level starts from the one
        before).
    target_kind
        ``render`` (a render of this model) or ``photo`` (anything else: frees the surface
        shadow, the albedo and skin colours and the wet-skin factor too).
    prior
        A prior on the wet / dry ratios (``_prior``): ``"thesis"`` (Table 4.2's ratios,
        ``Prior.thesis``), ``"none"`` or a ``Prior``; default (``None``) the thesis' for
        ``target_kind="photo"`` with ``solver="lm"``, else none. Only with ``solver="lm"``.
        ``options["prior"]`` reports it, the fitted ratios and its share of the loss.

    Returns
    -------
    A ``FitResult``: parameters, loss, standard errors, what the images do not determine,
    unknowns on a bound, factors, history. Bad input raises ``ValueError`` before solving.
    """
    if int(pyramid) != pyramid or pyramid < 1:
        raise ValueError(f"pyramid = {pyramid!r}: expected a number of levels >= 1")
    loss, sigma = photo_defaults(loss, texture_sigma, space, target_kind)
    pool = default_pool(pool, blur, target_kind)
    prior = prior_of(prior, target_kind, solver)
    kw = dict(solver=solver, max_steps=max_steps, mask=mask, fit_fu=fit_fu, prior=prior)
    kw.update(space=space, loss=loss, robust_scale=robust_scale, blur=blur, pool=pool)
    kw.update(pyramid=pyramid)
    kw.update(target_kind=target_kind)
    first = _fit(gbuffer, lights, targets, fus, start, free, progress=progress, **kw)
    if sigma == 0:  # one solve, asked for
        return dataclasses.replace(
            first, options={**first.options, "texture_passes": [_pass(first)]}
        )
    # the texture's part of the Jensen gap given back to the targets, then solved again
    # (_texture): the same shapes and options, so the same compiled programs
    corrected, note = second_targets(gbuffer, lights, targets, fus, mask, fit_fu, first, sigma)
    if corrected is None:  # nothing to correct by, or no texture: the first solve stands
        options = {**first.options, "texture_sigma": sigma, "texture_passes": [_pass(first)]}
        return dataclasses.replace(first, options={**options, "texture_note": note})
    # from the start again: resumed where the first ended, the second stays in its basin
    # (the dense sphere: blurred 3.05 / 4.92 against 3.00 / 4.81 from the start)
    # one count through both solves: the bar shows the finest level's steps (a pyramid's
    # coarser ones are not counted)
    counted = _counted(progress, first.levels[-1]["steps"])
    second = _fit(gbuffer, lights, corrected, fus, start, free, progress=counted, **kw)
    return _joined(first, second, sigma)


def _counted(progress, offset: int):
    """``progress`` with its steps, and the most steps, counted on from ``offset`` (the
    texture's second solve goes on from the first's last step)."""
    if progress is None or offset == 0:
        return progress

    def counted(step, n, losses, done):
        progress(offset + step, offset + n, losses, done)

    return counted


def _pass(r: FitResult) -> dict:
    """One solve of the texture's, as ``options["texture_passes"]`` lists it."""
    return {"steps": r.steps, "loss": r.loss, "converged": r.converged, "levels": r.levels}


def _joined(first: FitResult, second: FitResult, sigma: float) -> FitResult:
    """The second pass's result, with the first's steps and times added and both passes
    in ``options["texture_passes"]``."""
    offset = first.history[-1][0] if first.history else 0.0
    passes = [_pass(first), _pass(second)]
    return dataclasses.replace(
        second,
        steps=first.steps + second.steps,
        compile_s=first.compile_s + second.compile_s,
        run_s=first.run_s + second.run_s,
        prepare_s=first.prepare_s + second.prepare_s,
        history=first.history + [(offset + t, v) for t, v in second.history],
        options={**second.options, "texture_sigma": sigma, "texture_passes": passes},
    )


def _fit(
    gbuffer, lights, targets, fus, start, free, *, solver, max_steps, mask, progress, fit_fu,
    space, loss, robust_scale, blur, pool, pyramid, target_kind, prior,
) -> FitResult:  # fmt: skip
    """One solve of ``fit`` (no texture pass)."""
    opt, lm, problem = _problem_of(
        gbuffer,
        lights,
        targets,
        fus,
        start,
        free,
        solver,
        target_kind,
        mask=mask,
        fit_fu=fit_fu,
        space=space,
        loss=loss,
        robust_scale=robust_scale,
        blur=blur,
        pool=pool,
    )
    levels = problem.pyramid(pyramid)
    compile_s = prepare_s = run_s = 0.0
    history, report_levels, total_steps = [], [], 0
    nat = dict(problem.start_point)
    G = meat = prior_run = None
    for level, p in enumerate(reversed(levels)):
        finest = level == len(levels) - 1
        p = p.at(nat)
        args = p.args  # the hoisted state and the robust scale (a first pass)
        before = sum(p.program.waited.values())  # the waits, not compiles alongside
        prog_bar = progress if finest else None
        if lm is not None:
            term = PriorTerm(prior, p.program.keys_nl, p.plan, p.start) if prior else None
            run = run_lm(lm, p, max_steps=max_steps, progress=prog_bar, prior=term)
            y, lin_y, ok, steps = run.y, run.lin, run.converged, run.steps
            prior_run = run.prior
            G, meat = run.gram, run.meat
            hist, c_s, r_s = run.history, run.compile_s, run.run_s
            message = outcome(ok, run.finite, "the start is not finite")
        else:
            import optimistix as optx

            from ._stepping import run_steps

            srun = run_steps(opt, p.residual, p.y0, args, max_steps=max_steps, progress=prog_bar)
            y = {k: np.float64(v) for k, v in jax.device_get(srun.y).items()}
            lin_y, steps, hist = {}, srun.steps, srun.history
            ok = bool(srun.result == optx.RESULTS.successful)
            out_of_steps = bool(srun.result == optx.RESULTS.nonlinear_max_steps_reached)
            message = outcome(ok, out_of_steps, str(optx.RESULTS[srun.result]))
            c_s, r_s = srun.compile_s, srun.run_s
            G = meat = None
        nat.update(p.natural(y))
        nat.update({k: float(v) for k, v in lin_y.items()})
        offset = history[-1][0] if history else 0.0
        history += [(offset + tt, v) for tt, v in (hist if not history else hist[1:])]
        total_steps += steps
        c_s += before  # the programs compiled before the solve (prepare, a first pass)
        compile_s, prepare_s, run_s = compile_s + c_s, prepare_s + p.timings["prepare"], run_s + r_s
        report_levels.append(
            {
                "size": [int(p.shape[-1]), int(p.shape[-2])],
                "steps": int(steps),
                "loss": hist[-1][1],
                "converged": bool(ok),
                # each program: compiled in this run, or loaded from the kept ones (_kept)
                "programs": {k: "kept" if v else "compiled" for k, v in p.program.kept.items()},
                # and each one's own seconds loading, or tracing, lowering and compiling
                # (on a thread alongside other work, or where the fit waited for it: the
                # report's compile_seconds is the waiting only)
                "program_seconds": {
                    k: round(float(v), 4) for k, v in p.program.compile_times.items()
                },
            }
        )
    if G is None:  # an optimistix solver: one pass at the solution for the standard errors
        t0 = time.perf_counter()
        G, meat = p.normal_equations(y, {}, args, with_meat=True)
        compile_s += time.perf_counter() - t0
    options = dict(
        space=p.options.space,
        loss=p.options.loss,
        robust_scale=p.scale,
        blur=blur,
        pool=pool,
        texture_sigma=0.0,
        pyramid=len(levels),
        target_kind=target_kind,
        solver=str(solver),
        free=list(p.free),
        prior=None if prior is None else {"fields": prior.describe(), **(prior_run or {})},
    )
    return p.result(
        y,
        lin_y,
        G,
        meat,
        converged=ok,
        message=message,
        steps=total_steps,
        compile_s=compile_s,
        prepare_s=prepare_s,
        run_s=run_s,
        history=history,
        levels=report_levels,
        options=options,
    )


def fitted_inputs(gbuffer: GBuffer, lights, result: FitResult):
    """The G-buffer and lights that render ``result`` with ``shade``.

    Arguments
    ---------
    gbuffer, lights
        One view's, as given to ``fit``.
    result
        ``fit``'s result.

    Returns
    -------
    ``(gbuffer, lights)``: the albedo and skin colour times their fitted factors, the
    light colours times theirs (``scene.factor_gbuffer`` of ``result_factors``: the rule a
    scene applies a parameter file's factors by).
    """
    return factor_gbuffer(gbuffer, lights, result_factors(result, len(lights)))
