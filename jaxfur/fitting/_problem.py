"""One fit problem: its unknowns, its data and its loss, behind ``fit`` and ``fit_batch``.

``FitProblem.make`` checks the data (targets, masks, wetness, lights), reads the free set
into ``Unknown``s with their bounds (``_unknowns``) and builds the compiled programs
(``_program``: the data are arguments, the part that does not depend on the unknowns is
hoisted). ``residual(y, args)`` has optimistix's signature, so any optimistix solver runs
on it directly::

    problem = FitProblem.make(gbuffer, lights, targets, fus, start, free=("Kd", "Ks"))
    sol = optx.least_squares(
        problem.residual, optx.LevenbergMarquardt(1e-8, 1e-8), problem.y0, args=problem.args
    )
    fitted = problem.params(sol.value)

``fit`` drives it step by step (our LM on the normal equations, or any solver on the
residual, over an image pyramid if asked); ``fit_batch`` solves many problems of one
structure (``with_data``) as one vmapped, optionally sharded solve (``stack``). Both read
the result through ``result``: one residual count, one failure message, one report.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from ..model._concrete import to_device
from ..model._gbuffer import GBuffer
from ..model._params import WetDry
from ._checks import batch_sharding, check_data, check_lights
from ._losses import check_loss, default_pool, pool_gbuffer, pool_images, pool_masks, pyramid_levels
from ._losses import robust_scale as _robust_scale
from ._program import Options, Program
from ._residuals import SPACES, loss_space
from ._result import FitResult, result_of
from ._unknowns import (
    Unknown,
    bounds_plan,
    default_free,
    natural,
    start_values,
    to_params_checked,
    unconstrained,
    unknowns,
)


@dataclass(frozen=True, eq=False)
class FitProblem:
    """A fit problem: the unknowns, the fixed data and the loss, with a public residual.

    A frozen dataclass, not an ``eqx.Module``: a problem is host-side configuration (names,
    bounds, options) and a handle on its compiled programs; its data reach every compiled
    program as the explicit ``args`` (``residual(y, args)``), never through the module's
    own pytree, so nothing image-sized is ever baked into a program (issue 10) and no
    equinox filtering is needed around it. Make one with ``FitProblem.make``.

    Arguments
    ---------
    unknowns
        Every ``Unknown``: those a solver moves, then those projected out.
    moved
        The keys of ``y``.
    projected
        Albedo/skin factors our LM solves in closed form (empty unless ``project_linear``).
    plan
        ``bounds_plan`` of ``moved``.
    start
        The start ``WetDry``; the fixed fields keep theirs.
    gbuffer, lights
        The view(s) and lights.
    targets, fus, fit_fu
        ``(n, 3, h, w)`` linear targets, their ``(n,)`` wetness, which wetness is fitted.
    masks
        ``(n, h, w)``: the object's mask narrowed by the user's.
    per_view
        One G-buffer per target.
    options, robust_scale
        The loss (space, loss, blur) and the robust scale as given.
    free
        The free set as given.
    program
        The compiled programs (``_program.Program``), shared by ``with_data``'s problems.
    origin, start_point
        Natural values of every unknown: at the start, and where ``y0`` is (``origin``,
        or a coarser level's solution: ``at``).
    data
        Another G-buffer's roots for ``program`` (``with_data``), or ``None``.
    timings
        Seconds (``"prepare"``).
    """

    unknowns: tuple
    moved: tuple
    projected: tuple
    plan: tuple
    start: WetDry
    gbuffer: GBuffer
    lights: tuple
    targets: np.ndarray
    fus: np.ndarray
    fit_fu: tuple
    masks: np.ndarray
    per_view: bool
    options: Options
    robust_scale: float | None
    free: tuple
    program: Program
    origin: dict
    start_point: dict
    data: tuple | None = None  # another G-buffer's roots for ``program`` (``with_data``)
    timings: dict = field(default_factory=dict, repr=False)  # seconds: "prepare"

    @classmethod
    def make(
        cls,
        gbuffer: GBuffer,
        lights,
        targets,
        fus,
        start: WetDry,
        free=None,
        *,
        mask=None,
        fit_fu=None,
        space: str | None = None,
        loss: str = "l2",
        robust_scale: float | None = None,
        blur: float = 0.0,
        pool: int | None = 1,
        target_kind: str = "render",
        project_linear: bool = False,
    ) -> FitProblem:
        """Check the data and build the problem.

        Arguments
        ---------
        gbuffer
            One view (``(3, h, w)`` planes), or one per target (a leading target axis:
            ``stack_views``).
        lights
            ``Light``s (stacked per target with a per-target G-buffer, or shared).
        targets
            ``(n, 3, h, w)`` linear images.
        fus
            ``(n,)`` wetness of each target (the start, where ``fit_fu`` fits it).
        start
            The start parameters; the fixed fields keep theirs.
        free
            Names of the unknowns (``unknowns``); default ``default_free(target_kind)``.
        mask
            ``(h, w)`` or ``(n, h, w)``: narrows the G-buffer's own mask.
        fit_fu
            ``n`` booleans: which targets' wetness is an unknown.
        space, loss, robust_scale, blur
            The loss: ``linear`` or ``lab`` (default ``lab`` for ``target_kind="photo"``),
            ``l2``, ``huber`` or ``cauchy`` with its scale (default: from the start's
            residuals), a Gaussian blur of ``blur`` pixels of the masked residual.
        pool
            The residual of ``pool x pool`` blocks instead of single pixels
            (``_losses.pooled``): one of ``POOLS``, not with ``blur``; ``None``: the target
            kind's default (``default_pool``).
        target_kind
            ``render`` or ``photo``: the default free set and loss space.
        project_linear
            Solve the albedo and skin factors in closed form (variable projection; linear
            space only): they are then not in ``y``, and ``residual`` holds them at their
            start.

        Returns
        -------
        The ``FitProblem``. Bad data raise ``ValueError``; a free set that cannot be fitted
        raises ``FreeSetError`` (a ``ValueError`` naming ``free``).
        """
        check_loss(loss)
        space = loss_space(space, target_kind)
        if space not in SPACES:
            raise ValueError(f"unknown loss space {space!r}; choose from {', '.join(SPACES)}")
        if not (blur >= 0 and math.isfinite(blur)):
            raise ValueError(f"blur = {blur!r}: expected a sigma >= 0 in pixels")
        pool = default_pool(pool, blur, target_kind)  # checked (fit resolves the default)
        targets, fus, m, fit_fu, per_view = check_data(gbuffer, targets, fus, mask, fit_fu)
        n = targets.shape[0]
        lights = check_lights(lights, n, per_view)
        free = default_free(target_kind) if free is None else tuple(free)
        keys = unknowns(free, len(lights)) + [Unknown.fu(i) for i, on in enumerate(fit_fu) if on]
        projected = [k for k in keys if k.is_linear] if project_linear and space == "linear" else []
        moved = [k for k in keys if k not in projected]
        if not moved:  # nothing but linear unknowns: solve them as ordinary ones
            moved, projected = keys, []
        plan = bounds_plan(moved, start)
        opts = Options(space, loss, float(blur), int(pool))
        program = Program(gbuffer, lights, n, start, moved, projected, plan, fit_fu, opts)
        nat = start_values(keys, start, fus)
        return cls(
            tuple(moved + projected),
            tuple(moved),
            tuple(projected),
            tuple(plan),
            start,
            gbuffer,
            lights,
            targets,
            fus,
            fit_fu,
            m,
            per_view,
            opts,
            robust_scale,
            free,
            program,
            nat,
            dict(nat),
        )

    # -- other problems of the same structure ----------------------------------------------
    def with_data(self, gbuffer: GBuffer, targets, fus, mask=None) -> FitProblem:
        """The same problem (unknowns, bounds, lights, options, compiled programs) on other
        data of the same shapes and maps: one fit of a batch.

        Arguments
        ---------
        gbuffer, targets, fus, mask
            As ``make``'s.

        Returns
        -------
        A ``FitProblem`` sharing ``program``; data that do not fit its shapes or maps
        raise ``ValueError``.
        """
        targets, fus, m, _, per_view = check_data(gbuffer, targets, fus, mask, self.fit_fu)
        if per_view != self.per_view or targets.shape != self.targets.shape:
            raise ValueError(
                f"targets of shape {targets.shape} for a problem of {self.targets.shape}"
            )
        data = self.program.data_of(gbuffer)
        ref = (self.program.view_data, self.program.target_data)
        for a, b in zip(data, ref):
            if set(a) != set(b):
                raise ValueError(
                    f"the G-buffer has the maps {sorted(a)}, the problem {sorted(b)}: "
                    "the same maps are needed"
                )
        nat = start_values(self.unknowns, self.start, fus)
        return dataclasses.replace(
            self,
            gbuffer=gbuffer,
            targets=targets,
            fus=fus,
            masks=m,
            data=data,
            origin=nat,
            start_point=dict(nat),
            timings={},
        )

    def at(self, values: dict) -> FitProblem:
        """The problem started from other natural values.

        Arguments
        ---------
        values
            ``{Unknown: value}``, e.g. a coarser level's solution.

        Returns
        -------
        A ``FitProblem`` whose ``y0`` is there; the bounds and ``origin`` are kept.
        """
        return dataclasses.replace(self, start_point={**self.start_point, **values}, timings={})

    def pyramid(self, levels: int) -> list:
        """The problem at several sizes, for a coarse-to-fine fit.

        Arguments
        ---------
        levels
            Sizes at most (2x2 pooling while the coarsest side stays >= 16 pixels:
            ``_losses.pyramid_levels``).

        Returns
        -------
        A list of ``FitProblem``s, finest (``self``) first.
        """
        h, w = self.targets.shape[-2:]
        out = [self]
        for _ in range(pyramid_levels(h, w, int(levels)) - 1):
            p = out[-1]
            g, t, mm = pool_gbuffer(p.gbuffer), pool_images(p.targets), pool_masks(p.masks)
            prog = Program(
                g,
                self.lights,
                len(t),
                self.start,
                self.moved,
                self.projected,
                self.plan,
                self.fit_fu,
                self.options,
            )
            out.append(
                dataclasses.replace(p, gbuffer=g, targets=t, masks=mm, program=prog, timings={})
            )
        return out

    # -- the residual ----------------------------------------------------------------------
    @property
    def shape(self) -> tuple:
        """The residual's shape ``(n, 3, h, w)``."""
        return tuple(self.targets.shape)

    @property
    def size(self) -> int:
        """The number of residuals (what a mean squared residual divides by)."""
        return int(np.prod(self.shape))

    @property
    def n_eff(self) -> int:
        """The residuals that see the unknowns: 3 channels of every masked pixel, or of
        every block a mask touches with a pooled residual."""
        k = self.options.pool
        m = np.asarray(self.masks) > 0
        if k > 1:
            h, w = m.shape[-2:]
            m = np.pad(m, [(0, 0)] * (m.ndim - 2) + [(0, -h % k), (0, -w % k)])
            m = m.reshape(*m.shape[:-2], m.shape[-2] // k, k, m.shape[-1] // k, k).any(
                axis=(-3, -1)
            )
        return int(3 * m.sum())

    @cached_property
    def u0(self) -> dict:
        """The start on the host: ``{Unknown: u}`` of ``moved``, unconstrained (floats)."""
        return unconstrained({k: self.start_point[k] for k in self.moved}, self.plan)

    @cached_property
    def y0(self) -> dict:
        """The start: ``{Unknown: u}`` of ``moved``, unconstrained, in the sums' dtype."""
        return {k: jnp.asarray(v, self.program.acc) for k, v in self.u0.items()}

    @property
    def lin0(self) -> dict:
        """The start of the ``projected`` unknowns (natural values)."""
        return {k: jnp.asarray(self.start_point[k], self.program.acc) for k in self.projected}

    @cached_property
    def state(self) -> dict:
        """The hoisted data (``prepare``: computed once per problem)."""
        compiled = "prepare" in self.program.waited
        t0 = time.perf_counter()
        st = self.program.prepare(self.fus, self.targets, self.masks, self.data)
        jax.block_until_ready(st)
        dt = time.perf_counter() - t0
        # its run alone: less the wait for its compile (under keeping_programs the pass then
        # compiles ahead on a thread, alongside: Program._compile_ahead)
        self.timings["prepare"] = dt - (0.0 if compiled else self.program.waited["prepare"])
        return st

    def zeros_r(self):
        """A zero residual in the padded layout of the normal equations' ``r_old``."""
        return self.program.zeros_r()

    @cached_property
    def scale(self) -> float | None:
        """The robust loss's scale: as given, else from the residuals at ``y0`` (``None``
        for least squares with none given)."""
        if self.robust_scale is not None or self.options.loss == "l2":
            return self.robust_scale
        acc = self.program.acc
        out = self.program.normal_equations(
            self.y0,
            self.lin0,
            self.state,
            self.zeros_r(),
            jnp.asarray(self.fus, acc),
            jnp.ones((), acc),
        )
        # the median needs no image order: the residual and the masks as the pass lays
        # them out (padded, covered tiles first), read on the host (no XLA op to compile)
        r0 = np.asarray(out["r"])
        prog = self.program
        m = np.asarray(self.state["masks"])[..., prog.halo : prog.halo + r0.shape[-2], :] > 0
        mask = np.broadcast_to(m[:, None] if m.ndim == 3 else m[None, None], r0.shape)
        return _robust_scale(r0, mask, self.options.loss)

    @cached_property
    def args(self) -> tuple:
        """The data ``residual`` takes: ``(state, fus, scale)`` (no image is a constant of
        any program: pass these, or ``stack``'s, as optimistix's ``args``)."""
        acc = self.program.acc
        d = 1.0 if self.scale is None else float(self.scale)
        fus, d = (to_device(np.asarray(x, acc)) for x in (self.fus, d))  # transfers: no compile
        return (self.state, fus, d)

    def residual(self, y: dict, args) -> jax.Array:
        """The transformed residual, with optimistix's signature.

        Arguments
        ---------
        y
            ``{Unknown: u}`` of ``moved``, unconstrained (``y0`` is the start).
        args
            ``args`` (or one fit's slice of ``stack``'s).

        Returns
        -------
        ``(n, 3, h, w)`` in the unknowns' dtype: ``(image - target) * mask`` in the loss
        space, blurred if asked; for a robust loss ``sign(r) sqrt(2 rho(r))``, whose
        squares sum to the robust loss.
        """
        return self.program.residual(y, self.lin0, *args)

    # -- reading a solution ----------------------------------------------------------------
    def natural(self, y: dict) -> dict:
        """The natural values at a point.

        Arguments
        ---------
        y
            ``{Unknown: u}`` of ``moved`` (e.g. ``optx.least_squares(...).value``).

        Returns
        -------
        ``{Unknown: value}`` (host, float64) of the moved unknowns.
        """
        return natural({k: np.float64(v) for k, v in jax.device_get(y).items()}, self.plan)

    def params(self, y: dict) -> WetDry:
        """The parameters at a point.

        Arguments
        ---------
        y
            ``{Unknown: u}`` of ``moved``.

        Returns
        -------
        The ``WetDry`` (checked as ``FurParams``: ``ValueError`` if an iterate left what
        float can represent).
        """
        return to_params_checked({**self.start_point, **self.natural(y)}, self.start)

    def normal_equations(self, y: dict, lin: dict | None = None, args=None, with_meat=True):
        """The normal equations at a point, in one pass over the pixels.

        Arguments
        ---------
        y
            ``{Unknown: u}`` of ``moved``.
        lin
            ``{Unknown: value}`` of ``projected`` (default: their start).
        args
            The data (default ``self.args``).
        with_meat
            Also the sandwich's tile sums.

        Returns
        -------
        ``(G, meat)`` on the host in float64: ``G = [J r]ᵀ W [J r]`` (unknowns ``moved +
        projected``, the residual last) and ``Σ_tiles (Jᵀψ)(Jᵀψ)ᵀ``.
        """
        state, fus, d = self.args if args is None else args
        acc = self.program.acc
        lin = self.lin0 if lin is None else lin
        out = self.program.normal_equations(
            {k: jnp.asarray(v, acc) for k, v in y.items()},
            {k: jnp.asarray(v, acc) for k, v in lin.items()},
            state,
            self.zeros_r(),
            fus,
            d,
            with_meat,
        )
        return np.asarray(out["G"], np.float64), np.asarray(out["meat"], np.float64)

    def result(self, y, lin, G, meat, *, converged: bool, message: str, **run) -> FitResult:
        """The ``FitResult`` of a solution, as every driver reports it.

        Arguments
        ---------
        y
            ``{Unknown: u}`` of ``moved`` (unconstrained).
        lin
            ``{Unknown: value}`` of ``projected`` (natural).
        G, meat
            ``normal_equations`` at the solution (``None``: no standard errors).
        converged, message
            The solver's verdict and ``outcome``'s words (replaced when the parameters
            leave the model).
        run
            ``steps``, ``compile_s``, ``run_s``, ``history`` and optionally
            ``prepare_s``, ``levels``, ``options``.

        Returns
        -------
        A ``FitResult``: parameters (checked), standard errors, unknowns on a bound,
        factors, fitted wetness.
        """
        return result_of(self, y, lin, G, meat, converged=converged, message=message, **run)

    # -- many problems of one structure ----------------------------------------------------
    @staticmethod
    def stack(problems, shard: bool = True):
        """The ``args`` of several problems of one structure (``with_data``) stacked along a
        leading batch axis and, with several devices, sharded over them.

        Arguments
        ---------
        problems
            ``FitProblem``s sharing one ``program``.
        shard
            Split the batch over this process's devices (``batch_sharding``).

        Returns
        -------
        ``(args, sharding)``: ``args`` for ``vmap(problem.residual)``, and the sharding of
        the batch axis (``None`` on one device).
        """
        args = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[p.args for p in problems])
        sharding = batch_sharding(len(problems), shard)
        if sharding is not None:
            args = jax.device_put(args, sharding)
        return args, sharding
