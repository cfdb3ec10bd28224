"""Fitting dry and wet fur parameters to images (optimistix least squares).

The unknowns are a chosen subset of ``FurParams`` fields, tied between the dry and wet sets
where the SPEC shares them (only ``l, rb, Kd, Ks, p`` get a dry and a wet value). Bounds
come from reparametrisation, so no iterate can leave the model: positive fields are
``exp(u)``, factors in [0, 1] are ``sigmoid(u)``, cosines are ``tanh(u)``.
Several targets (wetness levels) of one G-buffer share one residual through ``vmap``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from .colour import linear_to_lab
from .gbuffer import GBuffer, Light
from .params import FIELDS, WET_FIELDS, FurParams, WetDry
from .shading import shade
from .solvers import SOLVERS, solver as make_solver  # noqa: F401  (SOLVERS: re-exported)
from .stepping import run_steps

DEFAULT_FREE = ("l", "rb", "Kd", "Ks", "p", "rho_reflect", "rho_transmit", "D")
_POSITIVE = {"l", "rb", "rt", "D", "Kd", "Ks", "p", "Kdskin"}
_UNIT = {"rho_reflect", "rho_transmit", "rho_surface", "s"}
_COSINE = {"wmin", "wmax"}


def _is_unit(name):
    return name in _UNIT or name.startswith("fu[")


_INSIDE = 1e-3  # a start on a bound of [0, 1] or [-1, 1] moves this far inside: the slope
# of sigmoid/tanh vanishes at the bound, and a solver could never leave it


def _to_u(name, v):
    """Natural value -> unconstrained coordinate, on the host (float64 NumPy)."""
    v = np.float64(v)
    if name in _POSITIVE:
        return np.log(v)
    if _is_unit(name):
        v = np.clip(v, _INSIDE, 1 - _INSIDE)
        return np.log(v) - np.log1p(-v)
    return np.arctanh(np.clip(v, -1 + _INSIDE, 1 - _INSIDE))


def _from_u(name, u, xp=jnp):
    """Unconstrained coordinate -> natural value: ``xp = jnp`` inside the residual,
    ``np`` on the host (no XLA dispatch for a handful of scalars)."""
    if name in _POSITIVE:
        return xp.exp(xp.clip(u, -80, 80))  # stays a positive normal float even in float32
    if _is_unit(name):
        return 1 / (1 + xp.exp(-u))
    return xp.tanh(u)


def _dtheta_du(name, theta):
    if name in _POSITIVE:
        return theta
    if _is_unit(name):
        return theta * (1 - theta)
    return 1 - theta**2


def unknowns(free) -> list[str]:
    """The names of the unknowns: ``dry.Kd``, ``wet.Kd`` for wet-varying fields, else ``D``."""
    out = []
    for name in free:
        if name not in FIELDS or name == "ni":
            raise ValueError(f"--params: {name!r} cannot be fitted; choose from {[f for f in FIELDS if f != 'ni']}")
        out += [f"dry.{name}", f"wet.{name}"] if name in WET_FIELDS else [name]
    return out


def _field(key):
    return key.split(".")[-1]


def pack(wd: WetDry, keys) -> dict:
    y = {}
    for k in keys:
        side = wd.wet if k.startswith("wet.") else wd.dry
        y[k] = jnp.asarray(_to_u(_field(k), np.asarray(getattr(side, _field(k)))), jnp.result_type(float))
    return y


def unpack(y: dict, base: WetDry, xp=jnp) -> WetDry:
    dry_changes, wet_changes = {}, {}
    for k, u in y.items():
        if k.startswith("fu["):
            continue
        v = _from_u(_field(k), u if xp is jnp else np.float64(u), xp)
        if k.startswith("dry."):
            dry_changes[_field(k)] = v
        elif k.startswith("wet."):
            wet_changes[_field(k)] = v
        else:  # shared
            dry_changes[k] = wet_changes[k] = v
    return WetDry(base.dry.replace(**dry_changes), base.wet.replace(**wet_changes))


SPACES = ("linear", "lab")


def to_space(images, space: str):
    """Linear ``(..., 3, h, w)`` images in the loss space: ``linear`` RGB, or CIE L*a*b*
    divided by 100 (``lab``: a residual of 0.01 is one ΔE*ab unit, perceptually even)."""
    if space == "linear":
        return images
    if space == "lab":
        flat = jnp.reshape(jnp.asarray(images), (-1, *images.shape[-3:]))
        return jnp.reshape(jax.vmap(linear_to_lab)(flat) / 100, images.shape)
    raise ValueError(f"unknown loss space {space!r}; choose from {', '.join(SPACES)}")


def image_residual(gb: GBuffer, wd: WetDry, lights, targets, fus, mask, per_view: bool = False, space: str = "linear"):
    """``(shade - target) * mask`` of every target through ``vmap``: an ``(n, 3, h, w)``
    array in the dtype of the unknowns (float64 when x64 is on), as optimistix requires.
    With ``per_view`` the G-buffer, the mask and the lights (see ``stack_views``) carry a
    leading target axis. ``targets`` are in the loss ``space`` (``to_space``).

    Not flattened on purpose: optimistix takes any pytree of residuals, and on XLA CPU a
    ``reshape(-1)`` of the vmapped image de-fuses the shading kernel (25 ms instead of
    4.8 ms at 2 × 256², forward; 13.5 vs 7.6 ms for a 6-column Jacobian)."""

    def one(g, t, f, k, li):
        img = shade(g, wd, li, fu=f)
        return ((linear_to_lab(img) / 100 if space == "lab" else img) - t) * k

    if per_view:
        r = jax.vmap(one)(gb, targets, fus, mask, tuple(lights))
    else:
        r = jax.vmap(lambda t, f: one(gb, t, f, mask, lights))(targets, fus)
    return r.astype(jnp.result_type(float))


def stack_views(gbuffers, lights) -> tuple[GBuffer, tuple]:
    """One G-buffer and one set of lights per target (several views or lightings) as the
    stacked ``GBuffer`` and lights ``fit`` takes: every plane and light field gains a
    leading target axis. The views must have the same size and the same optional maps;
    a view with fewer lights than another gets black ones."""
    gbuffers, lights = list(gbuffers), [tuple(li) for li in lights]
    if len(gbuffers) != len(lights) or not gbuffers:
        raise ValueError(f"stack_views: {len(gbuffers)} G-buffers and {len(lights)} light sets; expected one of each per view")
    for i, (g, li) in enumerate(zip(gbuffers, lights)):
        if g.shape != gbuffers[0].shape:
            raise ValueError(f"view {i} is {g.shape[1]}x{g.shape[0]}, view 0 is {gbuffers[0].shape[1]}x{gbuffers[0].shape[0]}: views must have one size")
        have = [f for f in ("mask", "wetness", "skin", "tangent_map", "drying") if getattr(g, f) is not None]
        want = [f for f in ("mask", "wetness", "skin", "tangent_map", "drying") if getattr(gbuffers[0], f) is not None]
        if have != want:
            raise ValueError(f"view {i} has the maps {have}, view 0 {want}: views must use the same maps")
        if not li:
            raise ValueError(f"view {i} has no lights")
    # views with fewer lights get black ones (colour 0 adds exactly nothing to 3.19)
    n = max(len(li) for li in lights)
    lights = [li + tuple(Light(li[0].direction, (0.0, 0.0, 0.0)) for _ in range(n - len(li))) for li in lights]
    stack = lambda *x: jnp.stack(x)  # noqa: E731
    gb = jax.tree_util.tree_map(stack, *gbuffers)
    return gb, tuple(jax.tree_util.tree_map(stack, *[li[j] for li in lights]) for j in range(n))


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
    history: list = field(default_factory=list)  # (seconds since the first step, loss): the start, then every step
    fus: list = field(default_factory=list)  # the wetness of each target (given or fitted)

    def report(self, truth: WetDry | None = None) -> dict:
        out = {
            "loss": self.loss, "steps": self.steps, "converged": self.converged, "message": self.message,
            "compile_seconds": self.compile_s, "run_seconds": self.run_s,
            "std_errors": self.std_errors, "correlations": self.correlations, "undetermined": self.undetermined,
            "params": self.params.to_dict(), "fu": self.fus,
            "history": [[round(t, 6), v] for t, v in self.history],  # (seconds, loss) per step
        }  # fmt: skip
        if truth is not None:
            err = {}
            for k in self.std_errors:
                if k.startswith("fu["):
                    continue
                side = "wet" if k.startswith("wet.") else "dry"
                fit_v = float(getattr(getattr(self.params, side), _field(k)))
                true_v = float(getattr(getattr(truth, side), _field(k)))
                err[k] = {"fit": fit_v, "truth": true_v, "abs_error": abs(fit_v - true_v),
                          "rel_error": abs(fit_v - true_v) / max(abs(true_v), 1e-12)}  # fmt: skip
            out["parameter_error"] = err
        return out


def fit(gbuffer: GBuffer, lights, targets, fus, start: WetDry, free=DEFAULT_FREE, *, solver="lm",
        max_steps: int = 100, mask=None, progress=None, fit_fu=None, bake: bool = True, space: str = "linear") -> FitResult:  # fmt: skip
    """Fit ``free`` fields to ``targets`` (``(n, 3, h, w)`` linear images at wetness ``fus``).

    All targets share the G-buffer and ``lights``, or each has its own (several views or
    lightings: ``gbuffer, lights = stack_views([gb1, gb2], [lights1, lights2])``); the
    residual is ``(shade - target) * mask`` of every target, through ``vmap``.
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
    targets = np.asarray(targets, np.float32)  # checks on the host: no XLA dispatch before the solve
    fus = np.asarray(fus, np.float32)
    hw = tuple(gbuffer.normal.shape[-2:])
    per_view = gbuffer.normal.ndim == 4  # one G-buffer per target: several views or cameras
    if targets.ndim != 4 or targets.shape[1:] != (3, *hw):
        raise ValueError(f"targets have shape {tuple(targets.shape)}; expected (n, 3, {hw[0]}, {hw[1]})")
    if per_view and gbuffer.normal.shape[0] != targets.shape[0]:
        raise ValueError(f"{gbuffer.normal.shape[0]} G-buffers for {targets.shape[0]} targets")
    if fus.shape != (targets.shape[0],):
        raise ValueError(f"{targets.shape[0]} targets but {fus.shape} wetness values")
    if not np.isfinite(targets).all():
        raise ValueError("a target image holds NaN or Inf pixels")
    m = np.asarray(gbuffer.mask if mask is None else mask, np.float32)
    if float(m.sum()) == 0:
        raise ValueError("the mask is empty: no pixel to fit")
    fit_fu = [False] * targets.shape[0] if fit_fu is None else [bool(v) for v in fit_fu]
    if len(fit_fu) != targets.shape[0]:
        raise ValueError(f"fit_fu has {len(fit_fu)} entries for {targets.shape[0]} targets")
    keys = unknowns(free) + [f"fu[{i}]" for i, on in enumerate(fit_fu) if on]
    lights = tuple(lights)
    if per_view and lights and jnp.ndim(lights[0].direction) == 1:  # one lighting for all views
        n = targets.shape[0]
        lights = tuple(jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), li) for li in lights)
    elif per_view and lights and lights[0].direction.shape[0] != targets.shape[0]:
        raise ValueError(f"{lights[0].direction.shape[0]} light sets for {targets.shape[0]} targets")
    y0 = pack(start, [k for k in keys if not k.startswith("fu[")])
    for i, on in enumerate(fit_fu):
        if on:
            y0[f"fu[{i}]"] = jnp.asarray(_to_u("fu[", fus[i]), jnp.result_type(float))
    n_res = targets.size

    def target_fus(y, given):
        return jnp.stack([jax.nn.sigmoid(y[f"fu[{i}]"]).astype(given.dtype) if on else given[i] for i, on in enumerate(fit_fu)])

    if space not in SPACES:
        raise ValueError(f"unknown loss space {space!r}; choose from {', '.join(SPACES)}")
    data = (gbuffer, jnp.asarray(to_space(targets, space)), jnp.asarray(fus), jnp.asarray(m))
    args = None if bake else data  # baked: the residual closes over the data

    def residual(y, a):
        gb, tg, fu, mm = data if bake else a
        return image_residual(gb, unpack(y, start), lights, tg, target_fus(y, fu), mm, per_view, space)

    t0 = time.perf_counter()
    jac = _jacobian_fn(residual, y0, args)  # the solve's Jacobian (our LM), the standard errors'
    jac_s = time.perf_counter() - t0
    run = run_steps(make_solver(solver), residual, y0, args, max_steps=max_steps, progress=progress, jacobian=jac)
    y, result, num_steps, run_s, history = run.y, run.result, run.steps, run.run_s, run.history
    compile_s = run.compile_s + jac_s
    ok = bool(result == optx.RESULTS.successful)
    message = "converged" if ok else str(optx.RESULTS[result])
    try:
        y = {k: np.asarray(v) for k, v in y.items()}
        params = unpack(y, start, np)
        params = WetDry(FurParams(**params.dry.to_dict()), FurParams(**params.wet.to_dict()))  # validate
    except ValueError as e:
        # the iterate diverged past what float can represent: report it, keep the start
        message = f"the solution leaves the model ({e}); the reported parameters are the start"
        params, ok, y = start, False, y0
    JTJ, rr = _gram(*jac(y), y, keys)
    loss = rr / n_res
    se, corr, undetermined = _uncertainty(JTJ, rr, int(3 * float(m.sum()) * (1 if per_view else targets.shape[0])), y, keys, start)
    fitted_fus = [float(1 / (1 + np.exp(-np.float64(y[f"fu[{i}]"])))) if on else float(fus[i]) for i, on in enumerate(fit_fu)]
    return FitResult(params, loss, int(num_steps), ok, message, compile_s, run_s, se, corr, undetermined, history, fitted_fus)


def _jacobian_fn(residual, y0, args):
    """``y -> (J, r)``: the residual and its forward-mode Jacobian (unknowns in
    ``ravel_pytree`` order), compiled ahead of time for these ``args``."""
    from .solvers import LevenbergMarquardt

    flat0, _ = ravel_pytree(y0)
    compiled = jax.jit(lambda y, a: LevenbergMarquardt.evaluate(lambda q, b: (residual(q, b), None), y, a)[:2]).lower(y0, args).compile()
    dt = flat0.dtype
    return lambda y: compiled({k: jnp.asarray(v, dt) for k, v in y.items()}, args)


def _gram(J, r, y, keys):
    """``JᵀJ`` (rows and columns in the order of ``keys``) and ``|r|²``, in float64."""
    names = list(y)
    flat_order = [names[int(i)] for i in np.asarray(ravel_pytree({k: float(i) for i, k in enumerate(names)})[0])]
    idx = [flat_order.index(k) for k in keys]
    J = np.asarray(J, np.float64).reshape(-1, J.shape[-1])[:, idx]
    r = np.asarray(r, np.float64).reshape(-1)
    return J.T @ J, float(r @ r)


def _gram_at(residual, y, args, keys):
    """``JᵀJ`` (float64) and ``|r|²`` at ``y``, from one jitted forward-mode Jacobian."""
    return _gram(*_jacobian_fn(residual, y, args)(y), y, keys)


def _uncertainty(JTJ, rr: float, n: int, y, keys, start):
    """Standard errors and correlations (natural units) from ``JᵀJ`` in the unconstrained
    coordinates, ``|r|²`` and the number ``n`` of residuals that see the unknowns."""
    k = len(keys)
    sigma2 = rr / max(n - k, 1)
    cov_u = sigma2 * np.linalg.pinv(JTJ, rcond=1e-10)
    wd = unpack(y, start, np)
    theta = np.array([
        float(_from_u("fu[", np.float64(y[kk]), np)) if kk.startswith("fu[") else float(getattr(wd.wet if kk.startswith("wet.") else wd.dry, _field(kk)))
        for kk in keys
    ])  # fmt: skip
    D = np.array([float(_dtheta_du(_field(kk), t)) for kk, t in zip(keys, theta)])
    cov = cov_u * np.outer(D, D)
    se = np.sqrt(np.maximum(np.diag(cov), 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov_u / np.sqrt(np.outer(np.diag(cov_u), np.diag(cov_u)))
    eig = np.linalg.eigvalsh(JTJ)
    undetermined = []
    flat = np.diag(JTJ) <= 1e-12 * max(np.diag(JTJ).max(), 1e-300)
    for kk in np.array(keys)[flat]:
        undetermined.append(f"{kk} does not change the images here (it sits on a bound of its range, or the scene does not use it)")
    if eig.max() > 0 and eig.min() < 1e-8 * eig.max():
        undetermined.append(f"J^T J is near singular (condition {eig.max() / max(eig.min(), 1e-300):.1e}): some combination is not determined")
    undetermined += _null_combinations(JTJ, keys, flat)
    for i in range(k):
        for j in range(i + 1, k):
            if np.isfinite(c[i, j]) and abs(c[i, j]) > 0.98:
                undetermined.append(f"{keys[i]} and {keys[j]} (correlation {c[i, j]:+.3f}): only a combination is determined")
    return (
        {kk: float(s) for kk, s in zip(keys, se)},
        {f"{keys[i]}~{keys[j]}": float(c[i, j]) for i in range(k) for j in range(i + 1, k) if np.isfinite(c[i, j])},
        undetermined,
    )


def _null_combinations(JTJ, keys, flat, rel: float = 1e-8) -> list[str]:
    """The directions the images do not see, in words: eigenvectors of the correlation-
    scaled ``JᵀJ`` (unknowns in their unconstrained coordinates: log for positive fields)
    with eigenvalue below ``rel`` of the largest, listing the unknowns that move along them.
    Pairs are left to the correlation test; an unknown with no effect at all is named apart."""
    live = ~flat
    if live.sum() < 3:
        return []
    d = np.sqrt(np.diag(JTJ)[live])
    C = JTJ[np.ix_(live, live)] / np.outer(d, d)
    w, V = np.linalg.eigh(C)
    names = np.array(keys)[live]
    out = []
    for lam, v in zip(w, V.T):
        if lam >= rel * w.max():
            break
        big = np.abs(v) >= 0.1 * np.abs(v).max()
        if big.sum() <= 2:
            continue
        v = v * np.sign(v[np.argmax(np.abs(v))])
        terms = " ".join(f"{c:+.2f}·{n}" for c, n in sorted(zip(v[big], names[big]), key=lambda t: -abs(t[0])))
        out.append(f"the combination {terms} does not change the images (unconstrained coordinates; eigenvalue {lam:.1e} of the scaled J^T J)")
    return out


def loss_plot(history, path, title="loss against time") -> None:
    """A small PNG of log10(loss) against wall time (PIL only: no plotting dependency)."""
    from PIL import Image, ImageDraw

    from ._io import write_atomic

    W, H, pad = 480, 300, 40
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    history = [h for h in history if np.isfinite(h[1])]
    if history:
        t = np.array([h[0] for h in history])
        L = np.log10(np.maximum(np.array([h[1] for h in history]), 1e-30))
        t1, l0, l1 = max(t.max(), 1e-9), L.min(), max(L.max(), L.min() + 1e-9)
        pts = [(pad + (W - 2 * pad) * ti / t1, H - pad - (H - 2 * pad) * (li - l0) / (l1 - l0)) for ti, li in zip(t, L)]
        d.line(pts, fill=(200, 60, 20), width=2)
        d.text((pad, 8), f"{title}: log10 loss {l1:.2f} .. {l0:.2f} over {t1:.2f} s", fill="black")
    d.rectangle([pad, pad, W - pad, H - pad], outline="black")
    write_atomic(path, lambda tmp: img.save(tmp, format="PNG"))
