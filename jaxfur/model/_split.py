"""The shading of (3.1)-(3.19) split for fits: partial evaluation given the free unknowns.

A fit varies a few parameters over many steps; most of the per-pixel tree (the frame, the
sines and cosines of every light, ``K``, the specular base, and every term of the fixed
fields: opacity, ``f_dir``, ``f_surface``...) does not depend on them. ``ShadingSplit``
writes the model as a small graph of named per-pixel nodes built from the model's own
functions (the same ones ``shade`` composes, in the same order, with the parameter factor
of each product applied last so that what is fixed is one stored plane), marks the nodes
that depend on a free root, and stores the *frontier*: the fixed nodes a free node reads.
``prepare`` computes the frontier once (its own compiled program); ``finish`` computes the
free rest from it, as many times as a solver asks. The frontier is pruned: a cheap node
(products, sums, selections) is replaced by its inputs where they take fewer bytes.

The lights are one axis, not one copy of the graph each: the per-light nodes (``L``,
``sinTL``, ``aL``, ``fdir``, ``whair``, ``diff``, ``spec``...) hold every light at once,
``(n, h, w)`` (the directions ``(n, 1, 1)`` against the ``(h, w)`` planes), and the light
sums read them a light at a time. ``prepare`` computes on that axis: its program holds one
copy of the per-light tree, which XLA compiles faster (it runs a little slower, once a
fit). ``finish`` (a step) evaluates what it recomputes per light, from the stored values
sliced to each light (``_evaluate(per_light=True)``), or on the light axis
(``per_light=False``): on the axis the pass compiles faster but runs slower a step, the
more so the larger the image (XLA stores a light-axis term whole, then reads it once per
light); per light it runs as fast as one copy of the graph a light did. A fit chooses by
its image size (``fitting._program.SMALL_FIT_PIXELS``; the measurements: the README's
*Fitting* section).

The outputs are the three colour terms of (3.19), each ``(3, h, w)``:

- ``H = sum_i I_i psi_diffuse_i w_hair_i * albedo`` (hair diffuse),
- ``Q = sum_i I_i w_skin_i * psi_skin`` (skin, 3.16-3.17),
- ``S = sum_i I_i w_hair_i psi_specular_i`` (hair specular, colourless; with the second,
  white lobe of R32, plus ``sum_i I_i (w_hair_i / f_dir_i) psi_specular2_i``),

so that ``H + Q + S`` is ``shade`` before its mask, and a fit can scale the albedo or the
skin colour (both enter linearly) without re-evaluating anything. With a specular tint
(R29) ``H`` gains ``tint S_0 albedo`` and ``S`` is ``(1 - tint) S_0``, ``S_0`` the sum
above. Tests check the sum against ``shade`` for every free set.

Roots (the names a caller provides): the G-buffer planes ``normal, tangent, view, albedo,
skin, tangent_map, wetness, drying, visibility`` (the cast shadows: on the light axis, a
factor of ``w_hair`` and ``w_skin``), the lights ``dirs`` ``(n, 3)`` and ``colors``
``(n, 3)``, one intensity factor ``I0, I1, ...`` per light, the global wetness ``fu`` and
every parameter ``dry.<field>`` / ``wet.<field>``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._concrete import concrete, to_device
from ._features import Features
from ._gbuffer import FLOAT_PLANES
from ._hair import (
    K_dihedral,
    f_dir,
    f_surface,
    facet_cosine,
    half_angle_power,
    psi_diffuse,
    specular_base,
    terminator_cosine,
)
from ._opacity import A_h, alpha_f
from ._params import FIELDS, WET_FIELDS
from ._safe import dot, normalize, safe_pow, sin_between
from ._tangents import hair_frame, specular_tangent
from ._wetness import local_wetness

OUTPUTS = ("H", "Q", "S")
# the nodes that make the light axis (of the lights' roots, and the cast shadows' planes)
_LIGHT_ORIGINS = ("L", "col", "vis")
GBUFFER_ROOTS = FLOAT_PLANES  # the G-buffer planes a caller provides


@dataclasses.dataclass(frozen=True)
class _Node:
    inputs: tuple[str, ...]
    fn: Callable
    cheap: bool = False  # products, sums, selections: worth recomputing to save memory
    sums_lights: bool = False  # sum_i col_i x_i over the light axis (inputs: col, x)


def _graph(f: Features, maps: tuple = ("wetness", "drying")) -> dict[str, _Node]:
    """The nodes of (3.1)-(3.19) for the terms ``f`` switches on (docs/model.md);
    ``maps``: which of the wetness and drying maps the G-buffer has."""
    g: dict[str, _Node] = {}

    def node(name, inputs, fn, cheap=False, sums_lights=False):
        g[name] = _Node(tuple(inputs), fn, cheap, sums_lights)

    frame_in = ("normal", "tangent", "view") + (("tangent_map",) if f.tangent_map else ())
    node("frame", frame_in, lambda *a: hair_frame(*a))
    for i, v in enumerate("NTE"):
        node(v, ("frame",), lambda fr, i=i: fr[i], cheap=True)
    if f.local_wetness:  # SPEC 5.2
        has = tuple(m for m in ("wetness", "drying") if m in maps)

        def wet(fu, *m):
            kw = dict(zip(has, m))
            return local_wetness(fu, kw.get("wetness"), kw.get("drying"), drying=f.drying)

        node("fu_local", ("fu", *has), wet)
    else:
        node("fu_local", ("fu",), lambda fu: fu, cheap=True)
    for name in FIELDS:  # (3.20): V_dry + fu (V_wet - V_dry) for the wet-varying fields
        if name in WET_FIELDS and f.wet_dry:
            node(
                f"P.{name}",
                (f"dry.{name}", f"wet.{name}", "fu_local"),
                lambda d, w, fu: d + fu * (w - d),
                cheap=True,
            )
        else:
            node(f"P.{name}", (f"dry.{name}",), lambda d: d, cheap=True)
    node("DA", ("P.D", "P.l", "P.rb", "P.rt"), lambda D, l, rb, rt: D * A_h(l, rb, rt), cheap=True)
    node("sTE", ("T", "E"), sin_between)
    node("sinTE", ("sTE",), lambda s: s[0], cheap=True)
    node("cTE", ("sTE",), lambda s: s[1], cheap=True)
    node("cosTE", ("T", "E"), dot)
    node("EN", ("E", "N"), dot)
    node(
        "aE",
        ("sinTE", "EN", "DA", "P.ni"),
        lambda s, en, da, ni: alpha_f(s, en, da, ni, finite_ni=f.finite_ni),
    )  # (3.15) of E
    if f.specular and f.shift:  # the lobe's tilted tangent T_s (R30)
        node("Ts", ("T", "N", "P.shift"), specular_tangent)
        node("sinTsE", ("Ts", "E"), lambda t, e: sin_between(t, e)[0])
        node("cosTsE", ("Ts", "E"), dot)
        lobe_view = ("cosTsE", "sinTsE")
    else:
        lobe_view = ("cosTE", "sinTE")
    # every light at once: the light nodes carry a leading light axis (the light's
    # directions are (n, 1, 1) against (h, w) planes), so the compiled program holds one
    # copy of the per-light tree, not one a light
    if f.n_lights > 0:
        node("L", ("dirs", "N"), _light_dirs)
        node("sTL", ("T", "L"), sin_between)
        node("sinTL", ("sTL",), lambda s: s[0], cheap=True)
        node("cTL", ("sTL",), lambda s: s[1], cheap=True)
        node("NL", ("N", "L"), dot)
        node("cosTL", ("T", "L"), dot)
        node(
            "aL",
            ("sinTL", "NL", "DA", "P.ni"),
            lambda s, nl, da, ni: alpha_f(s, nl, da, ni, finite_ni=f.finite_ni),
        )
        if f.hair_shadow:  # alpha_f(E) [1 - s alpha_f(L)], (3.18)
            node("shadow", ("aE", "aL", "P.s"), lambda e, a, s: e * (1 - s * a), cheap=True)
        else:
            node("shadow", ("aE",), lambda e: e, cheap=True)
        lobe_k = f.specular and f.lobe_k  # R35 reads K too
        if f.directional or lobe_k:
            node("K", ("cTL", "cTE", "sinTL", "sinTE"), K_dihedral)  # (3.4)
        if f.directional:
            node("fdir", ("K", "P.rho_reflect", "P.rho_transmit"), f_dir, cheap=True)
        else:  # K drops out of (3.5) when rho_reflect == rho_transmit
            node("fdir", ("P.rho_reflect",), lambda r: r, cheap=True)
        if f.surface_shadow:  # (3.6, 3.7)
            nl = "NL"
            if f.view_terminator:  # at the cosine shifted with the view (R36)
                node("NLv", ("NL", "EN", "P.wview"), terminator_cosine, cheap=True)
                nl = "NLv"
            node("fsurf", (nl, "P.rho_surface", "P.wmin", "P.wmax"), f_surface)
            node("g", ("fdir", "fsurf"), lambda a, b: a * b, cheap=True)
        else:
            node("g", ("fdir",), lambda a: a, cheap=True)
        if f.cast_shadow:  # light i's cast shadow scales its whole term (docs/model.md)
            node("vis", ("visibility",), lambda v: v, cheap=True)
            node("whair", ("shadow", "g", "vis"), lambda a, b, v: v * (a * b), cheap=True)
            wskin = lambda e, a, v: v * ((1 - e) * (1 - a))  # noqa: E731
            node("wskin", ("aE", "aL", "vis"), wskin, cheap=True)  # (3.17)
        else:
            node("whair", ("shadow", "g"), lambda a, b: a * b, cheap=True)
            node("wskin", ("aE", "aL"), lambda e, a: (1 - e) * (1 - a), cheap=True)  # (3.17)
        node("dsin", ("whair", "sinTL"), lambda a, b: a * b, cheap=True)
        node("diff", ("P.Kd", "dsin"), psi_diffuse, cheap=True)  # (3.1)
        factors = tuple(f"I_{i}" for i in range(f.n_lights))
        node("col", ("colors", *factors), lambda c, *I: c * jnp.stack(I)[:, None], cheap=True)
        if f.specular:
            if f.shift:
                node("sinTsL", ("Ts", "L"), lambda t, v: sin_between(t, v)[0])
                node("cosTsL", ("Ts", "L"), dot)
                lobe_light = ("cosTsL", "sinTsL")
            else:
                lobe_light = ("cosTL", "sinTL")
            node(
                "sb",
                (lobe_light[0], lobe_view[0], lobe_light[1], lobe_view[1]),
                lambda a, b, c, d: specular_base(a, b, c, d, convention=f.convention),
            )
            node("lobe", ("sb", "P.p"), lambda sb, p: safe_pow(sb[0], sb[1], p))
            lobe = "lobe"
            if lobe_k:  # gathered toward back-scattering (R35)
                node("kfac", ("K", "P.qK"), half_angle_power)
                node("lobek", ("lobe", "kfac"), lambda a, b: a * b, cheap=True)
                lobe = "lobek"
            node(
                "spec",
                ("whair", "P.Ks", lobe),
                lambda w, ks, lo: w * (ks * lo),
                cheap=True,
            )  # (3.2)
        if f.second_lobe:  # the second, white lobe of the unshifted T, outside f_dir (R32)
            if f.specular and not f.shift:
                base2 = "sb"  # the first lobe's base is T's
            else:
                base2 = "sb2"
                node(
                    "sb2",
                    ("cosTL", "cosTE", "sinTL", "sinTE"),
                    lambda a, b, c, d: specular_base(a, b, c, d, convention=f.convention),
                )
            node("lobe2", (base2, "P.p2"), lambda sb, p: safe_pow(sb[0], sb[1], p))
            if f.facet:  # weighted by how far its facet faces out of the coat (R34)
                node("fcos", ("L", "E", "T", "N"), facet_cosine)
                node("facet", ("fcos", "P.q2"), half_angle_power)
                node("lobe2f", ("lobe2", "facet"), lambda a, b: a * b, cheap=True)
                lobe2 = "lobe2f"
            else:
                lobe2 = "lobe2"
            w2 = ("shadow", "fsurf") if f.surface_shadow else ("shadow",)
            w2 += ("vis",) if f.cast_shadow else ()
            node("w2", w2, lambda *a: math.prod(a), cheap=True)  # w_hair / f_dir
            node("spec2", ("w2", "P.Ks2", lobe2), lambda w, k, lo: w * (k * lo), cheap=True)
    terms = {"H": "diff", "Q": "wskin", "S": "spec", "S2": "spec2"}
    for out, term in terms.items():
        if term in g:  # sum_i I_i c_i x_i, channels first
            node("sum" + out, ("col", term), _light_sum, cheap=True, sums_lights=True)
    skin = "skin" if f.skin else "albedo"
    node("skin3", (skin, "P.Kdskin"), lambda s, k: s * k, cheap=True)  # psi_skin (3.16)
    if f.tint and "sumS" in g:  # the lobe's colour (1 - t) + t albedo (R29)
        node("H", ("sumH", "sumS", "P.tint", "albedo"), lambda h, s, t, a: (h + t * s) * a, True)
        node("S1", ("sumS", "P.tint"), lambda s, t: (1 - t) * s, cheap=True)
    else:
        node("H", ("sumH", "albedo"), lambda s, a: s * a, cheap=True)
        if "sumS" in g:
            node("S1", ("sumS",), lambda s: s, cheap=True)
    # S: the white specular of both lobes (the second's, R32, untinted)
    white = tuple(n for n in ("S1", "sumS2") if n in g)
    if white:
        node("S", white, lambda *a: sum(a[1:], a[0]), cheap=True)
    node("Q", ("sumQ", "skin3"), lambda s, k: s * k, cheap=True)
    return g


def _light_dirs(dirs, N):
    """The lights' unit directions ``L`` from ``dirs`` ``(n, 3)``: each component
    ``(n, 1, ..., 1)``, a light axis before the axes of the planes (``N``'s)."""
    shape = (dirs.shape[0],) + (1,) * jnp.ndim(N[0])
    return normalize(tuple(dirs[:, k].reshape(shape) for k in range(3)), (0, 0, 1))


def _light_sum(col, x):
    """``sum_i col_i x_i``, channels first: ``col`` ``(n, 3)``, ``x`` ``(n, ...)`` (a
    term of every light) -> ``(3, ...)``."""
    if jnp.ndim(x) < 1 or jnp.shape(x)[0] != col.shape[0]:
        raise ValueError(
            f"ShadingSplit: a light term of shape {jnp.shape(x)} for {col.shape[0]} lights"
        )
    # a slice a light, not a reduction over the light axis: XLA's CPU loop emitters (the
    # fit's) emitted ``jnp.sum(..., axis=0)`` as its own loop over a stored (n, 3, ...)
    # product, and the pass ran 5x slower
    return _sum_of_lights(col, [x[i] for i in range(col.shape[0])])


def _sum_of_lights(col, terms):
    """``sum_i col_i terms_i``: ``col`` ``(n, 3)``, a term ``(...)`` a light."""
    out = 0
    for c, t in zip(col, terms):
        out = out + c[(...,) + (None,) * jnp.ndim(t)] * t
    return out


def _nbytes(struct) -> int:
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree_util.tree_leaves(struct))


@dataclasses.dataclass(frozen=True)
class ShadingSplit:
    """Which nodes a fit stores and which it recomputes, for one free set.

    ``features``: the terms (``Features.general()`` for the value flags of free fields);
    ``free``: the root names that vary (``dry.Kd``, ``wet.Kd``, ``fu``, ``I1``, ...);
    ``per_target``: root names with one value per target (``fu`` always; the G-buffer and
    lights too when every target has its own view). Build with ``ShadingSplit.make``.
    """

    features: Features
    free: frozenset
    per_target: frozenset
    frontier: tuple  # stored node names
    levels: tuple  # "target" or "view" for each frontier node
    nbytes: tuple  # bytes of each stored node (one view or one target)
    outputs: tuple  # the outputs that exist (S is absent without a specular term)
    maps: tuple = ("wetness", "drying")  # the maps the G-buffer has

    @classmethod
    def make(cls, features: Features, free, per_target, roots: dict) -> ShadingSplit:
        """Plan the split. ``roots`` maps every root name to its value or a
        ``jax.ShapeDtypeStruct`` of *one* view/target (used for shapes only)."""
        maps = tuple(m for m in ("wetness", "drying") if m in roots)
        g = _graph(features, maps)
        free, per_target = frozenset(free), frozenset(per_target) | {"fu"}
        outputs = tuple(o for o in OUTPUTS if o in g)
        needed, order = set(), []

        def visit(n):  # post-order: inputs before the node
            if n in needed:
                return
            needed.add(n)
            for m in g[n].inputs if n in g else ():
                visit(m)
            order.append(n)

        for o in outputs:
            visit(o)
        missing = [n for n in order if n not in g and n not in roots]
        if missing:
            raise ValueError(f"ShadingSplit: no value for the root(s) {missing}")
        dynamic, target = set(), set()
        for n in order:
            ins = g[n].inputs if n in g else ()
            if n in free or any(m in dynamic for m in ins):
                dynamic.add(n)
            if n in per_target or any(m in target for m in ins):
                target.add(n)
        shapes = _shapes(g, order, roots)
        # the frontier: fixed nodes read by a free node, and fixed outputs
        front = {m for n in order if n in dynamic and n in g for m in g[n].inputs}
        front = {m for m in front if m not in dynamic} | {o for o in outputs if o not in dynamic}
        front = _prune(g, front, dynamic, shapes, target, roots)
        front = [n for n in order if n in front]
        return cls(
            features,
            free,
            per_target,
            tuple(front),
            tuple("target" if n in target else "view" for n in front),
            tuple(_nbytes(shapes[n]) for n in front),
            outputs,
            maps,
        )

    def prepare(self, view: dict, target: dict, n_targets: int) -> tuple[dict, dict]:
        """The frontier: ``view`` holds the roots shared by all targets, ``target`` those
        with a leading target axis (``fu``, and the G-buffer and lights with one view per
        target). Returns ``(view_frontier, target_frontier)``, the latter with the target
        axis."""
        g = _graph(self.features, self.maps)
        want_v = [n for n, lv in zip(self.frontier, self.levels) if lv == "view"]
        want_t = [n for n, lv in zip(self.frontier, self.levels) if lv == "target"]
        shared = _shared(g, list(self.frontier))
        env_v = _evaluate(g, want_v, dict(view), shared)

        def one(t):
            env = _evaluate(g, want_t, {**view, **t}, shared)
            return {n: v for n, v in env.items() if n in want_t}

        env_t = jax.vmap(one, axis_size=n_targets)(target) if want_t else {}
        return {n: env_v[n] for n in want_v}, env_t

    def finish(
        self,
        view: dict,
        target: dict,
        free_view: dict,
        free_target: dict,
        n_targets: int,
        per_light: bool = True,
    ) -> dict:
        """The outputs ``{H, Q, S}`` with a leading target axis, from the frontier
        (``prepare``'s two dicts, possibly cut to a block of rows) and the free roots:
        ``free_view`` shared by all targets, ``free_target`` with the target axis.
        ``per_light``: what is recomputed, a light at a time (faster to run), else on the
        light axis (faster to compile; see the module doc)."""
        g = _graph(self.features, self.maps)

        def one(t, ft):
            env = {**view, **free_view, **t, **ft}
            out = _evaluate(g, self.outputs, env, per_light=per_light)
            return {o: out[o] for o in self.outputs}

        return jax.vmap(one, axis_size=n_targets)(target, free_target)

    def report(self) -> dict:
        """What is stored, per view and per target, in bytes."""
        return {
            "stored": {
                n: {"level": lv, "bytes": b}
                for n, lv, b in zip(self.frontier, self.levels, self.nbytes)
            },
            "bytes_per_view": int(
                sum(b for b, lv in zip(self.nbytes, self.levels) if lv == "view")
            ),
            "bytes_per_target": int(
                sum(b for b, lv in zip(self.nbytes, self.levels) if lv == "target")
            ),
        }


def _evaluate(g, want, env: dict, barrier=frozenset(), per_light: bool = False) -> dict:
    """Compute the nodes ``want`` (and what they need) into ``env``; the nodes in
    ``barrier`` are materialised (``lax.optimization_barrier``) rather than recomputed
    inside every consumer, which keeps a many-output program small to compile.

    ``per_light``: the light sums evaluate their term once per light, from the light-axis
    values (``L``, ``col``, the stored ones) sliced to that light, instead of on the light
    axis then sliced (``finish``: see the module doc)."""
    lit = _light_nodes(g) if per_light else frozenset()
    sliced: dict = {}  # light index -> that light's values

    def get(n):
        if n not in env:
            node = g[n]
            if per_light and node.sums_lights:
                col, x = node.inputs
                c = get(col)
                v = _sum_of_lights(c, [get_light(x, i) for i in range(c.shape[0])])
            else:
                v = node.fn(*(get(m) for m in node.inputs))
            env[n] = jax.lax.optimization_barrier(v) if n in barrier else v
        return env[n]

    def get_light(n, i):  # node n (on the light axis) for light i
        if n not in lit:
            raise ValueError(f"ShadingSplit: {n} is not on the light axis")
        mine = sliced.setdefault(i, {})
        if n not in mine:
            if n in env or n in _LIGHT_ORIGINS:  # made whole (stored, or L, col): sliced
                mine[n] = jax.tree_util.tree_map(lambda a: a[i], get(n))
            else:
                node = g[n]
                mine[n] = node.fn(*(get_light(m, i) if m in lit else get(m) for m in node.inputs))
        return mine[n]

    for n in want:
        get(n)
    return env


def _light_nodes(g) -> frozenset:
    """The nodes on the light axis: ``_LIGHT_ORIGINS`` and what reads them, up to the
    light sums."""
    lit: set = set()
    changed = True
    while changed:
        changed = False
        for n, node in g.items():
            if n in lit or node.sums_lights:
                continue
            if n in _LIGHT_ORIGINS or any(m in lit for m in node.inputs):
                lit.add(n)
                changed = True
    return frozenset(lit)


def _shared(g, want) -> frozenset:
    """Nodes that are not cheap and feed two or more of the nodes ``want`` needs."""
    uses: dict = {}
    seen = set()

    def visit(n):
        if n in seen or n not in g:
            return
        seen.add(n)
        for m in g[n].inputs:
            uses[m] = uses.get(m, 0) + 1
            visit(m)

    for n in want:
        visit(n)
    return frozenset(n for n, c in uses.items() if c >= 2 and n in g and not g[n].cheap)


def _shapes(g, order, roots) -> dict:
    """Every node's shape and dtype, from the roots' (one abstract evaluation, no
    computation)."""
    leaves = [n for n in order if n not in g]
    structs = {
        n: jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)), roots[n]
        )
        for n in leaves
    }

    def every(r):
        return _evaluate(g, [n for n in order if n in g], dict(r))

    return jax.eval_shape(every, structs)


def _prune(g, front, dynamic, shapes, target, roots) -> set:
    """Replace a stored cheap node by its fixed inputs while that stores fewer bytes
    (a target-level byte counts once per target: weighted 2, a guess of the usual count).
    Roots are free to store only if something else stores them already."""

    def cost(n):
        return _nbytes(shapes[n]) * (2 if n in target else 1)

    front = set(front)
    changed = True
    while changed:
        changed = False
        for n in sorted(front):
            if n not in g or not g[n].cheap:
                continue
            ins = [m for m in g[n].inputs if m not in dynamic]
            added = sum(cost(m) for m in set(ins) - front)
            if added < cost(n):
                front = (front - {n}) | set(ins)
                changed = True
                break
    return front


def root_values(gbuffer, lights_dirs, lights_colors, params, fu=None) -> dict:
    """The roots of a G-buffer, lights (stacked ``(n, 3)``), a ``WetDry`` and ``fu``, in
    the G-buffer's dtype; light factors ``I<i>`` are 1."""
    dt = gbuffer.dtype
    out = {n: getattr(gbuffer, n) for n in GBUFFER_ROOTS if getattr(gbuffer, n) is not None}
    out["dirs"] = jnp.asarray(lights_dirs, dt)
    out["colors"] = jnp.asarray(lights_colors, dt)
    for i in range(np.shape(lights_dirs)[-2]):
        out[f"I_{i}"] = to_device(np.ones((), dt))  # a transfer: no compile
    for side, p in (("dry", params.dry), ("wet", params.wet)):
        for name in FIELDS:
            out[f"{side}.{name}"] = jnp.asarray(getattr(p, name), dt)
    if fu is not None:
        known = concrete(fu)
        out["fu"] = jnp.asarray(fu, dt) if known is None else to_device(known.astype(dt))
    return out
