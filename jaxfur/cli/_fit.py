"""``jaxfur fit`` and ``jaxfur fit-batch``: fitting fur parameters from the command line.

A target is ``IMAGE:fu=F`` (``fu=?`` or ``fu=?F`` fits the wetness, from F), optionally
``:scene=S.toml`` for a target seen from another camera or under other lights than
``--scene`` (several views: each scene gives its G-buffer and lights). A batch manifest
(TOML) lists independent fits, one per animal, solved as one vmapped solve.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
import tomllib
from dataclasses import dataclass

from ._util import UsageError, progress_bar

_FIELDS_HELP = "comma-separated fields to fit (default: l,rb,Kd,Ks,p,rho_reflect,rho_transmit,D)"


def add_parsers(sub) -> None:
    f = sub.add_parser(
        "fit",
        help="fit dry/wet fur parameters to target images",
        description="Fit FurParams fields (dry and wet, tied where the SPEC shares them) to target images; "
        "writes params.json, report.json and loss.png into --out. Targets: IMAGE:fu=F[:scene=S.toml][:mask=M.png] "
        "(fu=? fits the wetness; scene= gives that target its own camera and lights: several views; "
        "mask= fits only its white pixels).",
    )
    f.add_argument(
        "--scene",
        metavar="TOML",
        help="scene whose G-buffer and lights the targets show (default: the built-in dog)",
    )
    f.add_argument(
        "--target",
        action="append",
        required=True,
        metavar="IMG:fu=F[:scene=S][:mask=M]",
        help="a target image (PNG/JPG sRGB, or .npy linear (3, h, w)) and its wetness; repeatable",
    )
    f.add_argument(
        "--mask",
        metavar="IMG",
        help="fit only where this image is white (> 0.5), for every target; "
        "a target's own :mask=M.png wins",
    )
    f.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    _common(f)
    b = sub.add_parser(
        "fit-batch",
        help="many independent fits (one per animal) as one batched solve",
        description="Fit every entry of a TOML manifest ([[fit]] name, scene, targets, truth) in one vmapped "
        "solve, sharded over all JAX devices; writes DIR/NAME/{params,report}.json and DIR/batch.json.",
    )
    b.add_argument("manifest", metavar="MANIFEST.toml")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    _common(b)


def _common(p) -> None:
    p.add_argument(
        "--solver",
        default="lm",
        help="lm (Levenberg-Marquardt), lm-qr (optimistix's stock LM), gn, bfgs, gd, adam",
    )
    p.add_argument("--params", dest="free", help=_FIELDS_HELP)
    p.add_argument(
        "--start", metavar="JSON", help="starting parameters (default: WetDry.default())"
    )
    p.add_argument("--truth", metavar="JSON", help="true parameters, to report the parameter error")
    p.add_argument("--max-steps", type=int, default=100, help="solver steps at most (default: 100)")
    p.add_argument(
        "--space",
        choices=("linear", "lab"),
        default="linear",
        help="loss space: linear RGB (default) or CIE L*a*b*/100 (perceptually even)",
    )


@dataclass
class Target:
    image: str
    fu: float
    fit_fu: bool
    scene: str | None
    mask: str | None = None


_OPTION = re.compile(r"^(fu|scene|mask)=(.*)$")


def parse_target(spec: str, base: str | None = None) -> Target:
    """``IMAGE:fu=F[:scene=S][:mask=M]``; relative paths against ``base`` (a manifest's folder)."""
    parts = spec.split(":")
    opts = {}
    while len(parts) > 1 and _OPTION.match(parts[-1]):
        key, value = _OPTION.match(parts.pop()).groups()
        if key in opts:
            raise UsageError(f"--target {spec!r}: {key}= given twice")
        opts[key] = value
    if "fu" not in opts:
        raise UsageError(
            f"--target {spec!r}: expected IMAGE:fu=F (or fu=? to fit it, fu=?F to fit it from F), optionally :scene=S.toml"
        )
    value = opts["fu"]
    fit_fu = value.startswith("?")
    value = (value[1:] or "0.5") if fit_fu else value
    try:
        fu = float(value)
    except ValueError:
        raise UsageError(f"--target {spec!r}: fu must be a number") from None
    if not (0.0 <= fu <= 1.0):
        raise UsageError(f"--target {spec!r}: fu = {fu:g} is outside [0, 1]")

    def resolve(path):
        return path if base is None or os.path.isabs(path) else os.path.join(base, path)

    scene, mask = opts.get("scene"), opts.get("mask")
    return Target(
        resolve(":".join(parts)),
        fu,
        fit_fu,
        resolve(scene) if scene else None,
        resolve(mask) if mask else None,
    )


def load_target(path: str, shape, where: str):
    """A target as a linear ``(3, h, w)`` float32 array (sRGB images are decoded)."""
    import numpy as np

    from ..model._colour import srgb_decode
    from ..scene._images import load_image

    if path.endswith(".npy"):
        try:
            img = np.load(path).astype(np.float32)
        except (OSError, ValueError) as e:
            raise UsageError(f"{where} {path}: cannot read ({e})") from None
        if img.ndim != 3 or img.shape[0] != 3:
            raise UsageError(
                f"{where} {path}: expected a (3, h, w) linear image, got shape {img.shape}"
            )
        if not np.isfinite(img).all():
            raise UsageError(f"{where} {path}: {int((~np.isfinite(img)).sum())} NaN/Inf values")
    else:
        img = np.asarray(
            srgb_decode(load_image(path, colour=False, where=f"{where} {path}").transpose(2, 0, 1))
        )
    if img.shape[1:] != tuple(shape):
        raise UsageError(
            f"{where} {path}: image is {img.shape[2]}x{img.shape[1]}, the scene renders {shape[1]}x{shape[0]}"
        )
    return img


def load_mask(path: str, shape, where: str):
    """A mask image (any PNG/JPG; white = fit this pixel) as a ``(h, w)`` bool array."""
    import numpy as np

    from ..scene._images import load_image

    img = load_image(path, colour=False, where=f"{where} {path}").mean(axis=-1) > 0.5
    if img.shape != tuple(shape):
        raise UsageError(
            f"{where} {path}: mask is {img.shape[1]}x{img.shape[0]}, the scene renders {shape[1]}x{shape[0]}"
        )
    if not img.any():
        raise UsageError(f"{where} {path}: the mask is black everywhere: no pixel to fit")
    return np.asarray(img)


def _settings(args):
    from ..fitting._fit import DEFAULT_FREE
    from ..fitting._solvers import SOLVERS
    from ..model._params import WetDry

    if args.solver not in SOLVERS:
        raise UsageError(f"--solver {args.solver!r}: choose from {', '.join(SOLVERS)}")
    if not (1 <= args.max_steps <= 10_000):
        raise UsageError(f"--max-steps {args.max_steps}: expected 1 to 10000")
    free = tuple(x.strip() for x in args.free.split(",")) if args.free else DEFAULT_FREE
    start = WetDry.load(args.start) if args.start else WetDry.default()
    truth = WetDry.load(args.truth) if args.truth else None
    return free, start, truth


def _make_out(path: str) -> None:
    if os.path.exists(path) and not os.path.isdir(path):
        raise UsageError(f"--out {path}: exists and is not a folder")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {path}: cannot create the folder ({e.strerror})") from None


def _write_json(path, obj) -> None:
    from ..io._atomic import write_atomic

    write_atomic(path, lambda tmp: open(tmp, "w").write(json.dumps(obj, indent=2) + "\n"))


def _command_line() -> str | None:
    return "jaxfur " + " ".join(sys.argv[1:]) if os.path.basename(sys.argv[0]) == "jaxfur" else None


def fit_command(args) -> int:
    import numpy as np

    from ..fitting._fit import fit, stack_views
    from ..render._render import scene_gbuffer
    from ..scene._file import load_scene
    from ._plot import loss_plot

    free, start, truth = _settings(args)
    targets = [parse_target(s) for s in args.target]
    scenes, gbs = {}, {}
    for t in targets:
        key = t.scene or args.scene
        if key not in scenes:
            scenes[key] = load_scene(key)
            gbs[key] = scene_gbuffer(scenes[key])
    keys = [t.scene or args.scene for t in targets]
    images = np.stack(
        [load_target(t.image, gbs[k].shape, "--target") for t, k in zip(targets, keys)]
    )
    if len(scenes) == 1:
        gb, lights = gbs[keys[0]], scenes[keys[0]].lights
    else:
        try:
            gb, lights = stack_views([gbs[k] for k in keys], [scenes[k].lights for k in keys])
        except ValueError as e:
            raise UsageError(f"--target ... :scene=: {e}") from None

    def mask_of(t, k):
        path = t.mask or args.mask
        return (
            load_mask(path, gbs[k].shape, "--target ...:mask=" if t.mask else "--mask")
            if path
            else np.ones(gbs[k].shape, bool)
        )

    mask = (
        np.stack([mask_of(t, k) for t, k in zip(targets, keys)])
        if args.mask or any(t.mask for t in targets)
        else None
    )
    _make_out(args.out)  # after every input is read: a bad one leaves no folder behind
    t0 = time.perf_counter()

    def progress(step, n, loss):
        progress_bar(step, n, f"fit [{args.solver}]", t0, f"loss {loss:.3e}")

    res = fit(
        gb,
        lights,
        images,
        [t.fu for t in targets],
        start,
        free,
        solver=args.solver,
        max_steps=args.max_steps,
        progress=progress,
        fit_fu=[t.fit_fu for t in targets],
        space=args.space,
        mask=mask,
    )
    if res.steps < args.max_steps:
        print(file=sys.stderr)
    report = res.report(truth)
    report["solver"] = args.solver
    report["space"] = args.space
    report["targets"] = [
        {
            "image": t.image,
            "fu": t.fu,
            "fu_fitted": t.fit_fu,
            "scene": k,
            "mask": t.mask or args.mask,
        }
        for t, k in zip(targets, keys)
    ]
    report["command"] = _command_line()
    _write_json(os.path.join(args.out, "report.json"), report)
    loss_plot(res.history, os.path.join(args.out, "loss.png"), title=f"{args.solver}")
    if res.converged:
        res.params.save(os.path.join(args.out, "params.json"))
    print(
        f"{res.message}: loss {res.loss:.3e} after {res.steps} steps (compile {res.compile_s:.2f} s, run {res.run_s:.2f} s); wrote {args.out}"
    )
    for line in res.undetermined:
        print(f"  not determined: {line}")
    return 0 if res.converged else 1


_MANIFEST_KEYS = {"name", "scene", "targets", "truth"}


def _manifest(path):
    try:
        with open(path, "rb") as fh:
            d = tomllib.load(fh)
    except FileNotFoundError:
        raise UsageError(f"manifest {path} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"manifest {path}: {e}") from None
    if set(d) - {"fit"} or not isinstance(d.get("fit"), list) or not d["fit"]:
        raise UsageError(
            f"manifest {path}: expected [[fit]] tables only (keys {sorted(_MANIFEST_KEYS)}), got {sorted(d)}"
        )
    base = os.path.dirname(os.path.abspath(path))
    fits, names = [], set()
    for i, e in enumerate(d["fit"]):
        where = f"manifest {path}: fit {i}"
        if set(e) - _MANIFEST_KEYS:
            raise UsageError(
                f"{where}: unknown key(s) {sorted(set(e) - _MANIFEST_KEYS)}; allowed {sorted(_MANIFEST_KEYS)}"
            )
        name = e.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name in names:
            raise UsageError(
                f"{where}: name {name!r} must be a unique folder name (letters, digits, _ . -)"
            )
        names.add(name)
        specs = e.get("targets")
        if not isinstance(specs, list) or not specs or not all(isinstance(s, str) for s in specs):
            raise UsageError(f"{where} ({name}): targets must be a list of 'IMAGE:fu=F' strings")
        targets = [parse_target(s, base) for s in specs]
        if any(t.fit_fu or t.scene or t.mask for t in targets):
            raise UsageError(
                f"{where} ({name}): a batch fit needs every fu given and one scene per fit (no fu=?, :scene= or :mask=)"
            )
        resolve = lambda p: (
            None if p is None else (p if os.path.isabs(p) else os.path.join(base, p))
        )  # noqa: E731
        fits.append((name, resolve(e.get("scene")), targets, resolve(e.get("truth"))))
    if len({len(f[2]) for f in fits}) > 1:
        raise UsageError(
            f"manifest {path}: every fit needs the same number of targets, got {[len(f[2]) for f in fits]}"
        )
    return fits


def fit_batch_command(args) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ..fitting._batch import fit_batch
    from ..model._params import WetDry
    from ..render._render import scene_gbuffer
    from ..scene._file import load_scene

    free, start, truth_all = _settings(args)
    entries = _manifest(args.manifest)
    scenes = [load_scene(scene) for _, scene, _, _ in entries]
    gbs = [scene_gbuffer(s) for s in scenes]
    for (name, *_), g in zip(entries, gbs):
        if g.shape != gbs[0].shape:
            raise UsageError(
                f"fit {name}: its scene renders {g.shape[1]}x{g.shape[0]}, the first {gbs[0].shape[1]}x{gbs[0].shape[0]}: one size per batch"
            )
    lights = scenes[0].lights
    for (name, *_), s in zip(entries, scenes):
        if len(s.lights) != len(lights) or any(
            not np.allclose(a.direction, b.direction) or not np.allclose(a.color, b.color)
            for a, b in zip(s.lights, lights)
        ):
            raise UsageError(
                f"fit {name}: its scene's lights differ from the first fit's; a batch shares one lighting"
            )
    images = np.stack(
        [
            np.stack([load_target(t.image, gbs[0].shape, f"fit {name}: target") for t in targets])
            for name, _, targets, _ in entries
        ]
    )
    fus = np.array([[t.fu for t in targets] for _, _, targets, _ in entries], np.float32)
    try:
        gb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *gbs)
    except ValueError as e:
        raise UsageError(
            f"the fits' scenes use different maps (wetness, tangent, drying): {e}"
        ) from None
    print(
        f"fit-batch: {len(entries)} fits x {fus.shape[1]} targets, {gbs[0].shape[1]}x{gbs[0].shape[0]}, {jax.device_count()} device(s)",
        file=sys.stderr,
    )
    t0 = time.perf_counter()

    def progress(step, n, losses, done):
        progress_bar(
            step,
            n,
            f"fit-batch [{args.solver}]",
            t0,
            f"{done}/{len(losses)} done, worst loss {float(np.max(losses)):.3e}",
        )

    res = fit_batch(
        gb,
        lights,
        images,
        fus,
        start,
        free,
        solver=args.solver,
        max_steps=args.max_steps,
        space=args.space,
        progress=progress,
    )
    if int(res.steps.max()) < args.max_steps:
        print(file=sys.stderr)
    _make_out(args.out)
    summary = {
        "solver": args.solver,
        "space": args.space,
        "compile_seconds": res.compile_s,
        "run_seconds": res.run_s,
        "devices": jax.device_count(),
        "command": _command_line(),
        "fits": {},
    }
    for (name, scene, targets, truth_path), r in zip(entries, res.fits):
        truth = WetDry.load(truth_path) if truth_path else truth_all
        out = os.path.join(args.out, name)
        os.makedirs(out, exist_ok=True)
        report = r.report(truth)
        report["targets"] = [{"image": t.image, "fu": t.fu, "scene": scene} for t in targets]
        _write_json(os.path.join(out, "report.json"), report)
        if r.converged:
            r.params.save(os.path.join(out, "params.json"))
        summary["fits"][name] = {
            "converged": r.converged,
            "message": r.message,
            "loss": r.loss,
            "steps": r.steps,
        }
        print(f"  {name}: {r.message}, loss {r.loss:.3e} after {r.steps} steps")
    _write_json(os.path.join(args.out, "batch.json"), summary)
    n_ok = int(res.converged.sum())
    print(
        f"{n_ok}/{len(entries)} fits converged (compile {res.compile_s:.2f} s, run {res.run_s:.2f} s); wrote {args.out}"
    )
    return 0 if n_ok == len(entries) else 1
