"""The compiled programs of a fit: ``prepare`` once, then one pass over the pixels per step.

Nothing image-sized is part of a compiled program: the G-buffer, the targets and the masks
are arguments, so compile time does not grow with the image and JAX's persistent
compilation cache serves the next fit of the same kind (same size, free set and options)
without compiling.

- ``prepare`` computes what does not depend on the free unknowns (``model._split``: the
  frontier of the shading graph for this free set), pads it to whole blocks of rows and
  puts the targets in the loss space. Its size is reported (``memory``).
- ``normal_equations`` is one pass over blocks of rows (``lax.fori_loop``): per block the
  residual, one forward-mode tangent per unknown (``jax.jvp`` of that unknown alone, so
  the terms it does not touch cost nothing), and their products: ``JᵀWJ``, ``JᵀWr``,
  ``sum rho(r)``, the reduction against the last accepted residual, and the tile sums of
  ``Jᵀψ`` for the sandwich standard errors. ``J`` is never formed beyond one block.
- ``linear_solve`` (variable projection): the albedo and skin factors enter the image
  linearly, ``a ⊙ H + b ⊙ Q + S``; one primal pass gives their per-channel normal
  equations, solved in closed form (``_projection.solve_linear``).
- Without a blurred residual the pixels are independent: ``prepare`` puts the tiles some
  mask covers first and the passes skip the blocks of rows that hold none (``_compact``).
- ``residual`` is the whole transformed residual, for the optimistix solvers
  (``FitProblem.residual``).

Under ``keeping_programs`` (the command line), the pass and the linear solve are compiled
ahead (``_kept.compile_ahead``): their arguments are the unknowns, ``prepare``'s output and
a few scalars, whose types are known once ``prepare`` is loaded or lowered, so a thread
loads them, or traces, lowers and compiles them, while ``prepare`` compiles and runs; the
caller joins it where the program is first needed. Outside, they compile when first
needed, in order. Either way a program is the one keyed by the types of the arguments it
is called with, and ``compile_times`` holds each program's own wall time, ``waited`` the
time its caller spent waiting for it.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import wait
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..model._colour import linear_to_lab
from ..model._concrete import concrete, to_device
from ..model._features import Features
from ..model._split import GBUFFER_ROOTS, ShadingSplit, root_values
from ._compact import permute_tiles, tile_order, unpermute_tiles
from ._kept import arg_types, compile_ahead, compile_program, keeping, kept_value
from ._losses import blur_rows_cols, gaussian_kernel, halo, pooled, rho, weight
from ._unknowns import CHANNELS, LINEAR, Unknown, natural

TILE = 8  # sandwich tiles are TILE x TILE pixels (all targets and channels together)
BLOCK_PIXELS = 16384  # pixels per block of rows at most
# values per block (pixels x targets x tangents): a block's tangents stay in cache. Measured
# on the strand sphere (two 320x240 targets, 23 tangents, 2-core AMD EPYC): blocks of 2560
# or 5120 pixels ran a pass in 0.24-0.44 s, of 16384 in 0.46-0.57 s (a loaded machine)
BLOCK_VALUES = 5120 * 24
_NOISE_ULPS = 4.0  # rounding of one residual, in ulps of the image (a guess, kept small)


@dataclass(frozen=True)
class Options:
    """The loss of a fit.

    Arguments
    ---------
    space
        ``linear`` or ``lab``.
    loss
        ``l2``, ``huber`` or ``cauchy``.
    blur
        Sigma in pixels of the blurred residual (0: none).
    pool
        Side in pixels of the square blocks whose mean the residual is (1: none;
        ``_losses.pooled``).
    """

    space: str = "linear"  # "linear" | "lab"
    loss: str = "l2"  # "l2" | "huber" | "cauchy"
    blur: float = 0.0  # sigma in pixels of the blurred residual; 0: none
    pool: int = 1  # side of the residual's blocks (a divisor of TILE); 1: per pixel


def block_rows(h: int, w: int, per_pixel: int = 1, halo_rows: int = 0) -> int:
    """Rows per block of the pass.

    Arguments
    ---------
    h, w
        The image size.
    per_pixel
        Values a pixel carries through the pass (targets x (tangents + 1)).
    halo_rows
        Rows a block reads beyond itself on each side (a blurred residual): a block is at
        least four times as tall, so the halo is not most of the work.

    Returns
    -------
    A multiple of ``TILE`` near ``BLOCK_VALUES / per_pixel`` pixels (or the halo's four),
    at most ``BLOCK_PIXELS`` and the image (rounded up).
    """
    rows = max(
        round(BLOCK_VALUES / max(per_pixel, 1) / (TILE * w)), math.ceil(4 * halo_rows / TILE)
    )
    want = max(1, min(rows, round(BLOCK_PIXELS / (TILE * w))))
    return TILE * max(1, min(math.ceil(h / TILE), want))


def _features(gb, start, n_lights: int, keys) -> Features:
    f = Features.of(gb, start, n_lights)
    fields = {k.field for k in keys if k.is_param}
    import dataclasses

    return dataclasses.replace(
        f,
        specular=f.specular or bool(fields & {"Ks", "p", "tint", "shift", "qK"}),
        tint=f.tint or "tint" in fields,  # a free tint or shift starting at 0 is still seen
        shift=f.shift or "shift" in fields,
        lobe_k=f.lobe_k or "qK" in fields,  # R35
        second_lobe=f.second_lobe or bool(fields & {"Ks2", "p2", "q2"}),  # R32
        facet=f.facet or "q2" in fields,  # R34: a free q2 starting at 0 is still seen
        directional=f.directional or bool(fields & {"rho_reflect", "rho_transmit"}),
        surface_shadow=f.surface_shadow or bool(fields & {"rho_surface", "wmin", "wmax", "wview"}),
        view_terminator=f.view_terminator or "wview" in fields,  # R36: a free wview at 0 too
        hair_shadow=f.hair_shadow or "s" in fields,
    )


class Program:
    """The compiled programs of one fit problem (one image size, free set and options);
    ``FitProblem`` makes and holds one.

    Arguments
    ---------
    gbuffer
        One view, or one per target with a leading axis (``per_view``).
    lights
        ``Light``s, stacked per target when ``per_view``.
    n_targets
        The number of targets.
    start
        The start parameters (``WetDry``).
    keys_nl
        The ``Unknown``s a solver moves, in unconstrained coordinates.
    keys_lin
        Linear ``Unknown``s solved in closed form.
    plan
        Bounds of ``keys_nl`` (``unknowns.bounds_plan``).
    fit_fu
        Which targets' wetness is an unknown.
    opts
        ``Options``.
    """

    def __init__(self, gbuffer, lights, n_targets, start, keys_nl, keys_lin, plan, fit_fu, opts):
        self.n = n_targets
        self.per_view = gbuffer.normal.ndim == 4
        self.keys_nl, self.keys_lin = list(keys_nl), list(keys_lin)
        self.plan, self.fit_fu, self.opts = plan, list(fit_fu), opts
        self.start = start
        self.dt = gbuffer.dtype
        self.acc = jnp.result_type(float)  # the unknowns' and the sums' dtype
        self.h, self.w = gbuffer.shape[-2:] if not self.per_view else gbuffer.normal.shape[-2:]
        # without a blur every pixel is independent: the covered tiles go first (_compact),
        # in a layout whose width is whole tiles
        self.compact = not opts.blur > 0
        self.wl = TILE * math.ceil(self.w / TILE) if self.compact else self.w
        self.halo = halo(opts.blur)
        per_pixel = n_targets * (len(self.keys_nl) + len(self.keys_lin) + 1)
        self.R = block_rows(self.h, self.wl, per_pixel, self.halo)
        # pixels x targets of the frame (covered or not): what decides a small fit's forms
        # (SMALL_FIT_PIXELS: batched tangents, the lights on the split's axis)
        self.pixel_targets = n_targets * self.h * self.w
        self.kernel = gaussian_kernel(opts.blur) if opts.blur > 0 else None
        self.nb = math.ceil(self.h / self.R)
        self.h_pad = self.nb * self.R
        n_l = len(lights)
        dirs, cols = (_stacked([getattr(li, k) for li in lights]) for k in ("direction", "color"))
        one = jax.tree_util.tree_map(lambda x: x[0], gbuffer) if self.per_view else gbuffer
        free_roots = {k.root for k in keys_nl if k.is_param or k.kind == "light"}
        if any(self.fit_fu):
            free_roots.add("fu")
        self.features = _features(one, start, n_l, keys_nl)
        roots = root_values(
            one, dirs[0] if self.per_view else dirs, cols[0] if self.per_view else cols, start, 0.0
        )
        view_roots = {"dirs", "colors", *[n for n in roots if n in GBUFFER_ROOTS]}
        per_target = {"fu"} | (view_roots if self.per_view else set())
        shapes = jax.tree_util.tree_map(lambda x: (jnp.shape(x), str(jnp.result_type(x))), roots)
        self.split = kept_value(  # ShadingSplit reads the roots' shapes only
            "split",
            (self.features, free_roots, per_target, shapes),
            lambda: ShadingSplit.make(self.features, free_roots, per_target, roots),
        )
        self.free_roots = free_roots
        self._dirs, self._cols, self._per_target = dirs, cols, per_target
        # the data: everything that is not free, as arguments
        self.view_data, self.target_data = self.data_of(gbuffer)
        self.n_lights = n_l
        self._compiled = {}
        self._ahead = {}  # program -> Future of its compile on a thread (_kept.compile_ahead)
        # program -> its own wall time loading, or tracing, lowering and compiling (on the
        # caller's thread or, compiled ahead, on its own, alongside the caller's work)
        self.compile_times = {}
        self.waited = {}  # program -> seconds the caller waited for it (compile_seconds)
        self.kept = {}  # program -> True when loaded from the kept programs (_kept)

    def data_of(self, gbuffer):
        """``(view_data, target_data)``: the roots of ``gbuffer`` (under this program's
        lights and start) that ``prepare`` takes, for another G-buffer of the same layout."""
        allr = root_values(gbuffer, self._dirs, self._cols, self.start)
        per_target, free = self._per_target, self.free_roots
        view = {k: v for k, v in allr.items() if k not in per_target and k not in free}
        target = {k: v for k, v in allr.items() if k in per_target and k != "fu"}
        return view, target

    # -- the layout of the padded arrays: halo rows, the image, padding to whole blocks ---
    def _pad(self, x):
        if not (hasattr(x, "ndim") and x.ndim >= 2 and tuple(x.shape[-2:]) == (self.h, self.w)):
            return x
        rows = (self.halo, self.h_pad - self.h + self.halo)
        pad = [(0, 0)] * (x.ndim - 2) + [rows, (0, self.wl - self.w)]
        return jnp.pad(x, pad)

    def _is_plane(self, x):
        rows = self.h_pad + 2 * self.halo
        return hasattr(x, "ndim") and x.ndim >= 2 and tuple(x.shape[-2:]) == (rows, self.wl)

    def _rows(self, x, b, n):
        if not self._is_plane(x):
            return x
        return jax.lax.dynamic_slice_in_dim(x, b * self.R, n, axis=x.ndim - 2)

    def _res_rows(self, r, b):
        """Block ``b`` of a residual array ``(n, 3, h_pad, wl)`` (no halo rows)."""
        return jax.lax.dynamic_slice_in_dim(r, b * self.R, self.R, axis=2)

    # -- prepare ---------------------------------------------------------------------------
    def _prepare(self, view_data, target_data, fus, targets, masks):
        t_roots = dict(target_data)
        if "fu" not in self.free_roots:
            t_roots["fu"] = fus.astype(self.dt)
        vf, tf = self.split.prepare(view_data, t_roots, self.n)
        tg = targets.astype(self.dt)
        if self.opts.space == "lab":
            tg = jax.vmap(linear_to_lab)(tg) / 100
        state = {
            "view": jax.tree_util.tree_map(self._pad, vf),
            "target": jax.tree_util.tree_map(self._pad, tf),
            "targets": self._pad(tg),
            "masks": self._pad(masks.astype(self.dt)),
        }
        if self.compact:  # the covered tiles first; the pass runs over their blocks only
            perm, blocks = tile_order(state["masks"], TILE, self.R)

            def move(x):
                return permute_tiles(x, perm, TILE) if self._is_plane(x) else x

            state = jax.tree_util.tree_map(move, state)
            state["perm"], state["blocks"] = perm, blocks
        return state

    def zeros_r(self):
        """A zero residual in the padded layout, ``(n, 3, h_pad, wl)`` (``r_old`` before any
        step)."""
        return to_device(np.zeros((self.n, 3, self.h_pad, self.wl), self.dt))

    def _blocks(self, state):
        """The pass's trip count: the blocks holding covered tiles (data), or all."""
        return state["blocks"] if self.compact else self.nb

    def to_layout(self, x, state):
        """An image-ordered array ``(..., h, w)`` in the padded layout of ``state`` (the
        inverse of ``to_image``: e.g. a residual to pass as ``r_old``)."""
        x = self._pad(jnp.asarray(x, self.dt))
        return permute_tiles(x, state["perm"], TILE) if self.compact else x

    def to_image(self, r, state):
        """A residual of the padded layout ``(n, 3, h_pad, wl)`` in image order ``(n, 3,
        h, w)`` (``state``: the ``prepare`` result it was computed from)."""
        if self.compact:
            r = unpermute_tiles(r, state["perm"], TILE)
        return r[:, :, : self.h, : self.w]

    def prepare(self, fus, targets, masks, data=None):
        """The hoisted state (compiled once, data as arguments); ``data``: ``data_of``
        another G-buffer (default: the one the program was made with)."""
        args = self._prepare_args(fus, targets, masks, data)
        ahead = self._compile_ahead if keeping() else None
        try:
            c = self._compile("prepare", self._prepare, *args, on_avals=ahead)
            return c(*args)
        except Exception:  # e.g. bad data: no compile ahead outlives the error (the process
            wait(list(self._ahead.values()))  # may end next: not under a running compile)
            raise

    def _prepare_args(self, fus, targets, masks, data=None) -> tuple:
        view, target = (self.view_data, self.target_data) if data is None else data
        return (
            view,
            target,
            jnp.asarray(fus, self.dt),
            jnp.asarray(targets, self.dt),
            jnp.asarray(masks, self.dt),
        )

    def compile_everything_ahead(self, fus, targets, masks) -> None:
        """Under ``keeping_programs``: compile ``prepare`` on a thread, and from its output
        types the pass and the linear solve on another (``_kept.compile_ahead``), for
        arguments of the types ``prepare(fus, targets, masks)`` takes; their values are not
        read. Another ``Program`` of the same problem (a later ``fit`` of the real data)
        gets these programs, or waits for them (``_kept.keeping_programs``)."""
        if keeping() and "prepare" not in self._compiled and "prepare" not in self._ahead:
            args = self._prepare_args(fus, targets, masks)
            job = ("prepare", self._prepare, args, self._compile_ahead)
            self._ahead.update(compile_ahead([job], self))

    def _compile_ahead(self, state) -> None:
        """Start the pass and the linear solve on a thread (``_kept.compile_ahead``); ``state``:
        ``prepare``'s output types."""
        if "pass" not in self._compiled and "pass" not in self._ahead:
            self._ahead.update(compile_ahead(self.ahead_jobs(state), self))

    def ahead_jobs(self, state) -> list:
        """``(name, fn, args)`` of the pass and (with linear unknowns) the linear solve, the
        arguments as ``jax.ShapeDtypeStruct``\\ s of the types ``compile_all`` calls them
        with (``state``: ``prepare``'s output, or its types)."""
        acc, sds = self.acc, jax.ShapeDtypeStruct
        u = {k: sds((), acc) for k in self.keys_nl}
        lin = {k: sds((), acc) for k in self.keys_lin}
        r0 = sds((self.n, 3, self.h_pad, self.wl), self.dt)  # zeros_r
        fus, delta = sds((self.n,), acc), sds((), acc)
        jobs = [("pass", self._pass, (u, lin, state, r0, fus, delta, sds((), bool)))]
        if self.keys_lin:
            jobs.append(("linear", self._linear, (u, state, r0, fus, delta)))
        return jobs

    def memory(self, state) -> dict:
        """Bytes of the hoisted state (what is stored between steps)."""

        def nbytes(t):
            return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(t)))

        out = {k: nbytes(v) for k, v in state.items()}
        out["residuals"] = 2 * nbytes(state["targets"])  # the accepted and the new residual
        out["total"] = int(sum(out.values()))
        out["stored_nodes"] = list(self.split.frontier)
        return out

    # what the programs never read (their data are arguments): left out of their key
    NOT_TRACED = (
        "_compiled",
        "_ahead",
        "compile_times",
        "waited",
        "kept",
        "view_data",
        "target_data",
    )

    def _compile(self, name, fn, *args, on_avals=None):
        """Program ``name`` for ``args``: compiled ahead (joined here: what failed there
        raises here), else compiled (or loaded) now (``_kept.compile_program``)."""
        if name in self._compiled:
            return self._compiled[name]
        t0 = time.perf_counter()
        future = self._ahead.pop(name, None)
        made = None if future is None else future.result()
        if made is None or made.types != arg_types(args):  # none, or for other types
            t1 = time.perf_counter()
            compiled, kept = compile_program(name, fn, self, args, on_avals)
            seconds = time.perf_counter() - t1
        else:
            compiled, kept, seconds = made.compiled, made.kept, made.seconds
        self._compiled[name], self.kept[name] = compiled, kept
        self.compile_times[name] = seconds
        self.waited[name] = time.perf_counter() - t0
        return compiled

    # -- the residual of one block ---------------------------------------------------------
    def _free(self, u: dict, lin: dict):
        """Free shading roots (shared, per target) and the linear factors from the
        unknowns: ``u`` unconstrained (``keys_nl``), ``lin`` natural (``keys_lin``)."""
        nat = natural(u, self.plan, jnp) if u else {}
        fv, dt = {}, self.dt
        for k in self.keys_nl:
            if k.is_param or k.kind == "light":
                fv[k.root] = nat[k].astype(dt)
        ft = {}
        if "fu" in self.free_roots:
            fus = []
            for i, on in enumerate(self.fit_fu):
                fus.append(nat[Unknown.fu(i)].astype(dt) if on else None)
            ft["fu"] = fus
        factors = {}
        for g in LINEAR:
            vals = []
            for c in CHANNELS:
                key = Unknown.factor(g, c)
                v = lin.get(key, nat.get(key))
                vals.append(jnp.ones((), dt) if v is None else jnp.asarray(v).astype(dt))
            factors[g] = jnp.stack(vals)
        return fv, ft, factors

    def _block_residual(self, state, u, lin, b, fus_given, delta):
        """The transformed residual of block ``b``: ``(n, 3, R, w)``."""
        img = self._block_image(state, u, lin, b, fus_given)
        return self._block_transform(state, b, img)

    def _block_image(self, state, u, lin, b, fus_given):
        """The model's linear image of block ``b`` with its halo rows: ``(n, 3, R + 2 halo,
        w)``."""
        n_ext = self.R + 2 * self.halo
        vf = jax.tree_util.tree_map(lambda x: self._rows(x, b, n_ext), state["view"])
        tf = jax.tree_util.tree_map(lambda x: self._rows(x, b, n_ext), state["target"])
        fv, ft, factors = self._free(u, lin)
        if "fu" in ft:
            ft = {
                "fu": jnp.stack(
                    [
                        v if v is not None else fus_given[i].astype(self.dt)
                        for i, v in enumerate(ft["fu"])
                    ]
                )
            }
        # a step's lights a light at a time on large images (faster steps), on the light
        # axis on small ones (a faster compile: SMALL_FIT_PIXELS)
        per_light = self.pixel_targets > SMALL_FIT_PIXELS
        out = self.split.finish(vf, tf, fv, ft, self.n, per_light=per_light)
        img = (
            factors["albedo"][:, None, None] * out["H"] + factors["skin"][:, None, None] * out["Q"]
        )
        if "S" in out:
            img = img + out["S"]
        return img

    def _block_transform(self, state, b, img):
        """Block ``b``'s residual from its linear image ``img`` (``_block_image``): to the
        loss space, less the target, masked and, with ``blur``, blurred within the mask."""
        n_ext = self.R + 2 * self.halo
        tg = self._rows(state["targets"], b, n_ext)
        m = self._rows(state["masks"], b, n_ext)
        if self.opts.space == "lab":
            img = jax.vmap(linear_to_lab)(img) / 100
        mm = m[:, None] if m.ndim == 3 else m[None, None]
        r = (img - tg) * mm
        if self.kernel is not None:  # normalised convolution, B(m r) / B(m), on the mask
            num = blur_rows_cols(r, self.kernel, valid_rows=True)
            den = blur_rows_cols(mm, self.kernel, valid_rows=True)
            inner = mm[..., self.halo : self.halo + self.R, :]
            r = jnp.where(inner > 0, num / jnp.where(den > 0, den, 1), 0) * inner
        if self.opts.pool > 1:  # block means, within whole tiles (the layout keeps them)
            r = pooled(r, mm, self.opts.pool)
        return r

    # -- one pass: the normal equations ----------------------------------------------------
    def _tangent_keys(self, with_lin: bool):
        return self.keys_nl + (self.keys_lin if with_lin else [])

    def _pass(self, u, lin, state, r_old, fus_given, delta, with_meat):
        keys = self._tangent_keys(True)
        K = len(keys) + 1
        acc, loss = self.acc, self.opts.loss
        ntile_w = math.ceil(self.wl / TILE)

        # traced once, as its own jaxpr: each jvp below transforms that jaxpr instead of
        # tracing the model again (XLA inlines the call: the same program, traced faster)
        image = jax.jit(self._block_image)

        def body(b, carry):
            G, f, act, meat, r_new, noise = carry

            def res(uu, ll):  # the linear image: the tangents are taken of it
                return image(state, uu, ll, b, fus_given)

            # one tangent per unknown, of that unknown alone (what it does not touch costs
            # nothing: symbolic zeros), or one vmapped jvp (for many, or a small image:
            # batched_tangents)
            if batched_tangents(len(keys), self.pixel_targets):
                # every tangent in one vmapped jvp: one primal, one traced tangent program
                onehot = {k: i for i, k in enumerate(keys)}
                tu = {k: (jnp.arange(K - 1) == onehot[k]).astype(v.dtype) for k, v in u.items()}
                tl = {k: (jnp.arange(K - 1) == onehot[k]).astype(v.dtype) for k, v in lin.items()}
                img, J = jax.vmap(lambda a, c: jax.jvp(res, (u, lin), (a, c)), out_axes=(None, 0))(
                    tu, tl
                )
            else:
                img = res(u, lin)
                cols = []
                for k in keys:
                    if k in u:
                        fn = lambda x, k=k: res({**u, k: x}, lin)  # noqa: E731
                        x0 = u[k]
                    else:
                        fn = lambda x, k=k: res(u, {**lin, k: x})  # noqa: E731
                        x0 = lin[k]
                    cols.append(jax.jvp(fn, (x0,), (jnp.ones_like(x0),))[1])
                J = jnp.stack(cols)
            # the residual, and the tangents through the transform (CIELAB, mask, blur) taken
            # once: its primal (a cube root a value) is not made again for every tangent, as
            # it was when each tangent went through it (XLA did not merge the copies); its
            # linear map vmapped over them, one copy in the program, not one a tangent
            r, transform = jax.linearize(lambda x: self._block_transform(state, b, x), img)
            J = jax.vmap(transform)(J)
            w = weight(r, delta, loss) if loss != "l2" else None
            sw = None if w is None else jnp.sqrt(w)
            A = jnp.concatenate([J, r[None]])  # (K, n, 3, R, w)
            if sw is not None:
                A = A * sw
            A2 = A.reshape(K, -1).astype(acc)  # sums in acc precision
            G = G + A2 @ A2.T  # one (K, m) x (m, K) product: the cheapest form on XLA CPU
            ro = self._res_rows(r_old, b)
            f = f + jnp.sum(rho(r, delta, loss)).astype(acc)
            act = act + jnp.sum(rho(ro, delta, loss) - rho(r, delta, loss)).astype(acc)

            # sandwich (only when asked; run_lm asks in every pass): tile sums of J^T psi(r)
            def tiles(meat):
                psi = r if w is None else w * r
                s = jnp.sum((J * psi).astype(acc), axis=(1, 2))  # (K-1, R, w)
                s = jnp.pad(s, ((0, 0), (0, 0), (0, ntile_w * TILE - self.wl)))
                s = s.reshape(K - 1, self.R // TILE, TILE, ntile_w, TILE).sum(axis=(2, 4))
                s = s.reshape(K - 1, -1)
                return meat + s @ s.T

            meat = jax.lax.cond(with_meat, tiles, lambda m: m, meat)
            r_new = jax.lax.dynamic_update_slice_in_dim(r_new, r, b * self.R, axis=2)
            # the loss's rounding: each residual carries a few ulps of the image and target
            tb = jax.lax.dynamic_slice_in_dim(state["targets"], b * self.R + self.halo, self.R, 2)
            a = jnp.abs(r) if w is None else w * jnp.abs(r)
            noise = noise + (
                _NOISE_ULPS * eps * jnp.sum(a * (jnp.abs(r) + 2 * jnp.abs(tb)))
            ).astype(acc)
            return G, f, act, meat, r_new, noise

        z = jnp.zeros((), acc)
        eps = jnp.finfo(self.dt).eps
        init = (
            jnp.zeros((K, K), acc),
            z,
            z,
            jnp.zeros((K - 1, K - 1), acc),
            jnp.zeros_like(r_old),
            z,
        )
        G, f, act, meat, r_new, noise = jax.lax.fori_loop(0, self._blocks(state), body, init)
        return {"G": G, "f": f, "actual": act, "meat": meat, "r": r_new, "noise": noise}

    def _linear(self, u, state, r_old, fus_given, delta):
        """Per-channel normal equations of the linear unknowns at ``u``, weighted by the
        IRLS weights of ``r_old``: ``(3, m + 1, m + 1)`` for ``[columns, r(lin = 0)]``."""
        keys = self.keys_lin
        zero = {k: jnp.zeros((), self.acc) for k in keys}
        loss = self.opts.loss
        m1 = len(keys) + 1

        block = jax.jit(self._block_residual)  # traced once (see _pass)

        def body(b, G):
            def res(ll):
                return block(state, u, ll, b, fus_given, delta)

            r0 = res(zero)
            cols = [
                jax.jvp(lambda x, k=k: res({**zero, k: x}), (zero[k],), (jnp.ones((), self.acc),))[
                    1
                ]
                for k in keys
            ]
            A = jnp.stack(cols + [r0])
            if loss != "l2":
                A = A * jnp.sqrt(weight(self._res_rows(r_old, b), delta, loss))
            per = [A[:, :, c].reshape(m1, -1).astype(self.acc) for c in range(3)]
            return G + jnp.stack([a @ a.T for a in per])  # a factor sees its channel only

        G0 = jnp.zeros((3, m1, m1), self.acc)
        return jax.lax.fori_loop(0, self._blocks(state), body, G0)

    def residual(self, u, lin, state, fus_given, delta):
        """The whole transformed residual ``(n, 3, h, w)`` (robust losses as
        ``sign(r) sqrt(2 rho(r))``, whose squares sum to the robust loss)."""

        def body(b, out):
            r = self._block_residual(state, u, lin, b, fus_given, delta)
            if self.opts.loss != "l2":
                r = jnp.sign(r) * jnp.sqrt(2 * rho(r, delta, self.opts.loss))
            return jax.lax.dynamic_update_slice_in_dim(out, r, b * self.R, axis=2)

        # every block (a static trip count: reverse mode, for the minimisers, needs one)
        shape = (self.n, 3, self.h_pad, self.wl)
        out = jax.lax.fori_loop(0, self.nb, body, jnp.zeros(shape, self.dt))
        return self.to_image(out, state).astype(self.acc)

    # -- compiled entry points -------------------------------------------------------------
    def normal_equations(self, u, lin, state, r_old, fus_given, delta, with_meat=False):
        """``[J r]ᵀ W [J r]`` (``"G"``, unknowns ``keys_nl + keys_lin``, the residual last),
        the loss ``"f"``, the reduction from ``r_old`` (``"actual"``), its rounding
        (``"noise"``), the new residual ``"r"`` and, ``with_meat``, the sandwich's
        ``"meat"``."""
        meat = with_meat
        if not isinstance(meat, jax.Array):  # a transfer: no compile (``to_device``)
            meat = to_device(np.asarray(bool(meat)))
        args = (u, lin, state, r_old, fus_given, delta, meat)
        return self._compile("pass", self._pass, *args)(*args)

    def linear_solve_gram(self, u, state, r_old, fus_given, delta):
        """The linear unknowns' per-channel normal equations at ``u`` (``_linear``)."""
        args = (u, state, r_old, fus_given, delta)
        return self._compile("linear", self._linear, *args)(*args)

    def compile_all(self, u, lin, state, fus_given, delta, solver_kind="lm"):
        """Compile the programs a solve needs now (or join their compiles ahead), so compile
        and run time are reported apart."""
        r0 = self.zeros_r()
        meat = to_device(np.asarray(False))
        self._compile("pass", self._pass, u, lin, state, r0, fus_given, delta, meat)
        if self.keys_lin:
            self._compile("linear", self._linear, u, state, r0, fus_given, delta)
        return r0


# From this many tangents (unknowns, linear factors included) the pass takes them all in
# one vmapped jvp instead of one jvp each. Measured on the strand sphere (two 320x240
# targets, idle 2-core AMD EPYC, cold compiles): 6 tangents, one each 1.4x faster a step;
# 10 (l, rb, Kd, Ks, p), one each 2.0x faster a step but 1.6x slower to compile (the same
# wall time); 22 (the photo set), batched 1.3x faster a step and 3.6x faster to compile
# (whole command 39 s -> 23 s). One jvp each skips what an unknown does not touch
# (symbolic zeros); many of them make a program XLA compiles slowly and fuses worse.
BATCHED_TANGENTS_FROM = 12
# A small fit: up to this many pixels x targets (the frame's, covered or not) the compile
# a program form saves is worth more than the steps it slows, so the pass takes all its
# tangents batched (for fewer than BATCHED_TANGENTS_FROM too) and its lights on the split's
# light axis (model/_split.py). The default dog, Kd, Ks, p (6 tangents), two targets:
# batched, the pass compiled in 0.40 s instead of 0.66 s (traced and lowered in 0.22 s
# instead of 0.30 s) and ran 1.37x longer a step (512^2: 18.2 against 13.3 ms; 1024^2: 65
# against 47 ms); the cold 512x384 command 3.44-3.57 s against 3.74-3.78 s, the warm one
# the same (1.67-1.71 s). The light axis: 0.03 s off that pass's compile, 0.23-0.34 s off
# the photo set's (22 tangents, 320^2, two targets) for 4 % a step. 2^20 pixel-targets
# (1024^2 with one target) is about where 30 steps cost the 0.3 s saved.
SMALL_FIT_PIXELS = 2**20


def batched_tangents(n_tangents: int, pixel_targets: int) -> bool:
    """Whether the pass takes its ``n_tangents`` tangents in one vmapped jvp (else one jvp
    each), for ``pixel_targets`` pixels x targets (the frame's, covered or not)."""
    return n_tangents >= BATCHED_TANGENTS_FROM or pixel_targets <= SMALL_FIT_PIXELS


def _stacked(vectors) -> jax.Array:
    """The lights' vectors stacked on the second-to-last axis (by a transfer where all are
    known now: no compile, ``_concrete.to_device``)."""
    values = [concrete(v) for v in vectors]
    if all(v is not None for v in values):
        return to_device(np.stack(values, axis=-2))
    return jnp.stack([jnp.asarray(v) for v in vectors], axis=-2)
