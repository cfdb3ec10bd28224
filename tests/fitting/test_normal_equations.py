"""LM's normal equations from one blockwise pass (``_program.Program._pass``) against the
explicit Jacobian in float64: ``[J r]ᵀ W [J r]``, the loss, the reduction and the sandwich
tile sums, for free sets that touch every kind of node, several blocks of rows, robust
weights, blurred residuals, the CIELAB space, several views and the linear unknowns.

The reference residual is written independently of the split: ``model.shade`` of a
G-buffer and lights carrying the factors, NumPy's separable blur (``_regions.blur_within``)
and the loss formulas written out here."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.fitting import _program
from jaxfur.fitting._program import Options, Program
from jaxfur.fitting._regions import blur_within
from jaxfur.fitting._unknowns import (
    Unknown,
    bounds_plan,
    natural,
    start_values,
    to_params,
    unconstrained,
    unknowns,
)
from jaxfur.model import Light
from jaxfur.render import scene_gbuffer

PROMISED = 1e-10  # the brief's bound, relative to the largest entry
REGRESSION = 1e-12  # measured: ~2e-16


@pytest.fixture(scope="module")
def dog64():
    sc = small_default_scene(24, 18)
    return scene_gbuffer(sc).astype(jnp.float64), sc.lights


@pytest.fixture(scope="module")
def sphere16():
    sc = jaxfur.analytic_scene("sphere", 16, dtype=jnp.float64, wetness="height", tangent_map=True)
    return sc.gbuffer, sc.lights


def _reference(
    gb, lights, keys_nl, keys_lin, plan, start, fit_fu, fus, targets, masks, opts, delta
):
    """``(J, r)`` of the transformed residual, all unknowns, from ``shade``."""
    n = targets.shape[0]

    def residual(u, lin):
        nat = natural(u, plan, jnp)
        wd = to_params(nat, start)

        def factor(g, c):
            k = Unknown.factor(g, c)
            return lin.get(k, nat.get(k, 1.0))

        a = jnp.stack([factor("albedo", c) for c in "rgb"])
        b = jnp.stack([factor("skin", c) for c in "rgb"])
        out = []
        for t in range(n):
            g = jax.tree_util.tree_map(lambda x, t=t: x[t], gb) if gb.normal.ndim == 4 else gb
            lt = (
                [Light(li.direction[t], li.color[t]) for li in lights]
                if gb.normal.ndim == 4
                else list(lights)
            )
            lt = [
                Light(li.direction, li.color * nat.get(Unknown.light(i), 1.0))
                for i, li in enumerate(lt)
            ]
            skin = g.skin if g.skin is not None else g.albedo
            g2 = dataclasses.replace(
                g, albedo=g.albedo * a[:, None, None], skin=skin * b[:, None, None], mask=None
            )
            fu = nat[Unknown.fu(t)] if fit_fu[t] else fus[t]
            img = jaxfur.shade(g2, wd, lt, fu=fu)
            tg = jnp.asarray(targets[t])
            if opts.space == "lab":
                img, tg = jaxfur.linear_to_lab(img) / 100, jaxfur.linear_to_lab(tg) / 100
            out.append((img - tg) * masks[t])
        return jnp.stack(out)

    def flat(v):
        u = dict(zip(keys_nl, v[: len(keys_nl)]))
        lin = dict(zip(keys_lin, v[len(keys_nl) :]))
        return residual(u, lin)

    return flat


def _explicit_gram(flat, v0, masks, opts, delta):
    # the explicit Jacobian, a column per forward-mode derivative (one compile of one jvp)
    jvp = jax.jit(lambda v, t: jax.jvp(flat, (v,), (t,)))
    eye = np.eye(v0.size)
    cols = [np.asarray(jvp(v0, jnp.asarray(e))[1]) for e in eye]
    r = np.asarray(jvp(v0, jnp.asarray(eye[0]))[0])
    cols = cols + [r]
    if opts.blur > 0:  # normalised blur inside each target's mask, then masked again
        out = []
        for c in cols:
            out.append(
                np.stack([blur_within(c[t], masks[t] > 0, opts.blur) for t in range(len(c))])
                * (masks[:, None] > 0)
            )
        cols = out
    if opts.pool > 1:  # each k x k block's masked mean times sqrt(its pixels), spread / k
        k, out = opts.pool, []
        for c in cols:
            pooled = np.zeros_like(c)
            for t in range(c.shape[0]):
                m = masks[t] > 0
                for y in range(0, c.shape[-2], k):
                    for x in range(0, c.shape[-1], k):
                        cover = m[y : y + k, x : x + k]
                        if cover.any():
                            mean = c[t, :, y : y + k, x : x + k][:, cover].mean(axis=1)
                            value = mean * np.sqrt(cover.sum()) / k
                            pooled[t, :, y : y + k, x : x + k] = value[:, None, None]
            out.append(pooled)
        cols = out
    r = cols[-1]
    if opts.loss == "huber":
        w = np.where(np.abs(r) <= delta, 1.0, delta / np.maximum(np.abs(r), 1e-300))
        rho = np.where(np.abs(r) <= delta, 0.5 * r * r, delta * (np.abs(r) - 0.5 * delta))
    else:
        w, rho = np.ones_like(r), 0.5 * r * r
    A = np.stack([c.reshape(-1) for c in cols])
    G = (A * w.reshape(-1)) @ A.T
    return G, float(rho.sum()), cols


def _case(
    gb,
    lights,
    free,
    *,
    fit_fu=(False, False),
    fus=(0.0, 1.0),
    opts=None,
    vp=False,
    truth=None,
    delta=1.0,
    keep=None,
):
    opts = opts or Options()
    start = jaxfur.WetDry.default()
    truth = truth or jaxfur.preset("tiger")
    n = len(fus)
    tg_gb = jax.tree_util.tree_map(lambda x: x[0], gb) if gb.normal.ndim == 4 else gb
    targets = np.stack(
        [
            np.asarray(
                jaxfur.shade(
                    tg_gb,
                    truth,
                    lights
                    if gb.normal.ndim == 3
                    else [Light(li.direction[0], li.color[0]) for li in lights],
                    fu=f,
                )
            )
            for f in fus
        ]
    )
    targets = targets + 0.05 * np.sin(np.arange(targets.size)).reshape(targets.shape)  # mismatch
    hw = targets.shape[-2:]
    mask = np.asarray(tg_gb.mask, np.float64)
    masks = np.stack([mask] * n)
    masks[-1, :, : hw[1] // 3] = 0  # one target narrowed by a user mask
    if keep is not None:  # a user mask on every target
        masks = masks * keep
    keys = unknowns(free, len(lights)) + [Unknown.fu(i) for i, on in enumerate(fit_fu) if on]
    keys_lin = [k for k in keys if k.kind in ("albedo", "skin")] if vp else []
    keys_nl = [k for k in keys if k not in keys_lin]
    plan = bounds_plan(keys_nl, start)
    nat = start_values(keys, start, fus)
    nat = {k: v * (1.1 if k.kind != "fu" else 1) for k, v in nat.items()}  # off start
    nat = {
        k: (min(v, 0.9) if k.kind == "fu" or k.name in ("rho_surface", "s") else v)
        for k, v in nat.items()
    }
    u = unconstrained({k: nat[k] for k in keys_nl}, plan)
    lin = {k: nat[k] for k in keys_lin}
    prog = Program(gb, lights, n, start, keys_nl, keys_lin, plan, list(fit_fu), opts)
    state = prog.prepare(np.array(fus), targets, masks)
    # an accepted residual: zero outside its target's mask, in the pass's layout
    r_img = 0.01 * np.cos(np.arange(n * 3 * prog.h * prog.w)).reshape(n, 3, prog.h, -1)
    r_old = prog.to_layout(r_img * (masks[:, None] > 0), state)
    out = prog.normal_equations(
        {k: jnp.asarray(v) for k, v in u.items()},
        {k: jnp.asarray(v) for k, v in lin.items()},
        state,
        r_old,
        jnp.asarray(fus, jnp.float64),
        jnp.asarray(delta, jnp.float64),
        with_meat=True,
    )
    flat = _reference(
        gb, lights, keys_nl, keys_lin, plan, start, fit_fu, fus, targets, masks, opts, delta
    )
    v0 = jnp.array([u[k] for k in keys_nl] + [lin[k] for k in keys_lin])
    G_ref, f_ref, cols = _explicit_gram(flat, v0, masks, opts, delta)
    return prog, out, G_ref, f_ref, cols, (r_old, state), delta


def _check(out, G_ref, f_ref, prog, old, cols, delta, loss="l2"):
    r_old, state = old  # the last accepted residual, and the layout it is in
    G = np.asarray(out["G"])
    err = np.max(np.abs(G - G_ref)) / np.max(np.abs(G_ref))
    assert err <= PROMISED
    assert err <= REGRESSION, err
    assert abs(float(out["f"]) - f_ref) <= REGRESSION * f_ref
    r = np.asarray(prog.to_image(out["r"], state))
    assert np.max(np.abs(r - cols[-1])) <= 1e-12 * max(np.max(np.abs(cols[-1])), 1)
    ro = np.asarray(prog.to_image(r_old, state))
    if loss == "huber":

        def rho(x):
            return np.where(np.abs(x) <= delta, 0.5 * x * x, delta * (np.abs(x) - 0.5 * delta))
    else:

        def rho(x):
            return 0.5 * x * x

    act = float(np.sum(rho(ro)) - np.sum(rho(r)))
    assert abs(float(out["actual"]) - act) <= 1e-10 * max(abs(act), f_ref)
    # the sandwich's tile sums: (J^T psi) over 8 x 8 tiles of all targets and channels
    a = np.abs(r)
    w = np.ones_like(r) if loss == "l2" else np.where(a <= delta, 1, delta / np.maximum(a, delta))
    psi = w * r
    k = len(cols) - 1
    h, wd = prog.h, prog.w
    tiles = []
    for y in range(0, prog.h_pad, 8):
        for x in range(0, wd, 8):
            tiles.append(
                [float(np.sum((cols[j] * psi)[:, :, y : y + 8, x : x + 8])) for j in range(k)]
            )
    T = np.array(tiles).T
    meat = T @ T.T
    assert np.max(np.abs(np.asarray(out["meat"]) - meat)) <= 1e-10 * np.max(np.abs(meat))
    del h


@pytest.mark.parametrize(
    # against the explicit Jacobian with --extensive, one program a tangent (fits of fewer
    # than 12 unknowns) and batched (14 s: the suite's limit); in the default suite the
    # fits through the same pass recover their truth (test_fit.py, test_losses.py) and the
    # other cases of this file check the sums
    "tangents",
    [
        pytest.param("each", marks=pytest.mark.extensive),
        pytest.param("batched", marks=pytest.mark.extensive),
    ],
)
def test_every_kind_of_node_robust_blurred_several_blocks(sphere16, monkeypatch, tangents):
    """One unknown of every kind of node (opacity and the ordered fields, specular lobe,
    exponent, tint and shift, directional and surface shadow, hair shadow, skin) on a sphere
    with a wetness map and a tangent map; Huber weights, a sigma = 1.5 px blur (halo rows)
    and blocks of 8 rows (2 blocks); the tangents one jvp each or all in one vmapped jvp
    (what a fit of many unknowns takes). The extensive test frees whole fields, dry and
    wet."""
    monkeypatch.setattr(_program, "BLOCK_PIXELS", 8 * 16)
    monkeypatch.setattr(_program, "batched_tangents", lambda k, px: tangents == "batched")
    gb, lights = sphere16
    free = ("dry.l", "rt", "D", "wet.Ks", "dry.p", "tint", "shift", "rho_transmit", "wmin", "s")
    free += ("wet.Kdskin",)
    if tangents == "each":  # one program a tangent: every kind of root, fewer of each
        free = ("dry.l", "wet.Ks", "shift", "wmin", "wet.Kdskin")
    opts = Options(loss="huber", blur=1.5)
    prog, out, G_ref, f_ref, cols, r_old, d = _case(gb, lights, free, fus=(0.3, 0.8), opts=opts,
                                                    delta=0.02)  # fmt: skip
    assert prog.nb == 2 and prog.halo == 5
    _check(out, G_ref, f_ref, prog, r_old, cols, d, loss="huber")


def test_pooled_residual_robust_in_lab_with_tiles_moved(sphere16, monkeypatch):
    """A pooled residual (``Options.pool``: 4 x 4 blocks) in CIELAB with Huber weights,
    blocks the narrowed mask covers in part, and the covered tiles moved to the front (the
    pooling stays inside whole tiles): the normal equations, loss, residual, reduction and
    tile sums equal the explicit float64 Jacobian's, pooled block by block in NumPy."""
    monkeypatch.setattr(_program, "BLOCK_PIXELS", 8 * 16)  # blocks of one row of tiles
    gb, lights = sphere16
    keep = np.ones((16, 16))
    keep[:8, 8:] = 0  # tile 1 left out: tiles 2 and 3 move up
    opts = Options(space="lab", loss="huber", pool=4)
    prog, out, G_ref, f_ref, cols, old, d = _case(
        gb, lights, ("dry.l", "wet.Ks"), fus=(0.3, 0.8), opts=opts, keep=keep, delta=0.01
    )
    assert list(np.asarray(old[1]["perm"]))[:3] == [0, 2, 3]
    # the references' blocks: constant over each 4 x 4, and some partly masked
    r = cols[-1]
    assert np.allclose(r[..., ::4, ::4].repeat(4, -2).repeat(4, -1), r)
    _check(out, G_ref, f_ref, prog, old, cols, d, loss="huber")


def test_one_jvp_each_in_the_default_suite(sphere16, monkeypatch):
    """The pass with one jvp per tangent (what a fit of few unknowns on a large image
    takes; every fit of the default suite is small and batched) against the explicit
    Jacobian: two kinds of node, two targets, one block."""
    monkeypatch.setattr(_program, "batched_tangents", lambda k, px: False)
    gb, lights = sphere16
    prog, out, G_ref, f_ref, cols, old, d = _case(gb, lights, ("dry.l", "wet.Ks"), fus=(0.3, 0.8))
    _check(out, G_ref, f_ref, prog, old, cols, d)


def test_which_fits_take_their_tangents_batched():
    """Many tangents, or a small image (pixels x targets up to 2^20); else one jvp each."""
    assert _program.batched_tangents(12, 10**9)
    assert _program.batched_tangents(6, 2 * 512 * 384)  # the command's fit
    assert _program.batched_tangents(6, 2**20) and not _program.batched_tangents(6, 2**20 + 1)
    assert not _program.batched_tangents(11, 2 * 1024 * 1024)


@pytest.mark.extensive  # the default suite: the layout (test_compact.py) and every fit
def test_covered_tiles_first_and_empty_blocks_skipped(sphere16, monkeypatch):
    """Without a blur the pass moves the covered 8 x 8 tiles to the front and runs over
    their blocks only: with the top-right and bottom-left tiles masked out on both targets,
    tile 3 moves into block 0 and block 1 is never shaded; the normal equations, loss,
    residual, reduction and tile sums still equal the explicit float64 Jacobian's."""
    monkeypatch.setattr(_program, "BLOCK_PIXELS", 8 * 16)  # blocks of one row of tiles
    gb, lights = sphere16
    keep = np.ones((16, 16))
    keep[:8, 8:] = keep[8:, :8] = 0
    free = ("dry.l", "wet.Ks")  # the layout is under test here, not the kinds of node
    prog, out, G_ref, f_ref, cols, old, d = _case(gb, lights, free, fus=(0.3, 0.8), keep=keep)
    state = old[1]
    assert prog.compact and prog.nb == 2 and int(state["blocks"]) == 1
    assert list(np.asarray(state["perm"])) == [0, 3, 1, 2]
    _check(out, G_ref, f_ref, prog, old, cols, d)


@pytest.mark.extensive  # the projection itself: test_losses.py, in the default suite
@pytest.mark.parametrize("tangents", ["each", "batched"])
def test_wetness_lights_and_linear_factors_by_projection(dog64, monkeypatch, tangents):
    monkeypatch.setattr(_program, "batched_tangents", lambda k, px: tangents == "batched")
    gb, lights = dog64
    prog, out, G_ref, f_ref, cols, r_old, d = _case(
        gb, lights, ("wet.Ks", "light[1]", "albedo", "skin"), fit_fu=(False, True),
        fus=(0.0, 0.6), vp=True)  # fmt: skip
    assert [k.name for k in prog.keys_lin] == [
        f"{g}.{c}" for g in ("albedo", "skin") for c in "rgb"
    ]
    _check(out, G_ref, f_ref, prog, r_old, cols, d)


@pytest.mark.extensive
def test_plain_least_squares_on_the_sphere(sphere16):
    gb, lights = sphere16
    free = ("l", "rb", "rt", "D", "Kd", "Ks", "p", "rho_transmit", "rho_surface", "wmin",
            "wmax", "s", "Kdskin")  # fmt: skip
    prog, out, G_ref, f_ref, cols, r_old, d = _case(gb, lights, free, fus=(0.3, 0.8))
    _check(out, G_ref, f_ref, prog, r_old, cols, d)


@pytest.mark.extensive
def test_lab_space_and_several_views(dog64):
    gb, lights = dog64
    gbs, ls = jaxfur.stack_views([gb, gb], [lights, lights[:1]])
    prog, out, G_ref, f_ref, cols, r_old, d = _case(gbs, ls, ("Kd", "rb", "albedo"),
                                                    opts=Options(space="lab"))  # fmt: skip
    assert prog.per_view and not prog.keys_lin  # no projection in L*a*b*: not linear there
    _check(out, G_ref, f_ref, prog, r_old, cols, d)
