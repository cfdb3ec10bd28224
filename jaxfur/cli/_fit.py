"""``jaxfur fit`` and ``jaxfur fit-batch``: fitting fur parameters from the command line.

A target is ``IMAGE:fu=F`` (``fu=?`` or ``fu=?F`` fits the wetness, from F), optionally
``:scene=S.toml`` for a target seen from another camera or under other lights than
``--scene`` (several views: each scene gives its G-buffer and lights). A batch manifest
(TOML) lists independent fits, one per animal, solved as one vmapped solve (``_batch``).

Every check that can be made before solving is made before solving: options, the output
folder (not created until the results are written), parameter files, scenes, targets and
masks (sizes from the file headers), outputs against inputs, memory. Every fit writes its
``params.json``, converged or not: ``report.json`` says which, and which parameters sit on
a bound. Per target it also writes ``residual_<i>.png`` (the ΔE*ab heat map, 0 black to 20
white) and ``compare_<i>.png`` (reference | fit | ΔE), and ``report.json`` holds ΔE
statistics per region (lit, shadowed, silhouette band, highlights).

JAX's persistent compilation cache is on for ``fit`` and ``fit-batch`` (in
``$XDG_CACHE_HOME/jaxfur/xla``, default ``~/.cache/jaxfur/xla``; ``--no-compile-cache``
turns it off): the fit programs take the images as arguments, so the second fit of the
same kind (image size, free set, options) compiles nothing. ``fit`` also keeps its own
compiled programs (``fitting._kept``, in ``$XDG_CACHE_HOME/jaxfur/programs``; off with the
same flag, or alone with ``JAXFUR_KEEP_PROGRAMS=0``), so that the second fit does not
trace them either.
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from dataclasses import dataclass

from ._interrupt import check_interrupt, writing_outputs
from ._util import (
    UsageError,
    add_asset_cache,
    add_compile_cache,
    add_max_pixels,
    jax_compile_cache,
    progress_bar,
)

_FIELDS_HELP = (
    "comma-separated unknowns: fields (Kd: dry and wet), one side (wet.Kd), albedo, skin "
    "(RGB factors), light[i] or lights (intensity factors); default: by --target-kind"
)
FIT_FILES = ("params.json", "report.json", "loss.png")


def add_parsers(sub) -> None:
    f = sub.add_parser(
        "fit",
        help="fit dry/wet fur parameters to target images",
        description="Fit FurParams fields (dry and wet, tied where the SPEC shares them) to target "
        "images; writes params.json, report.json and loss.png into --out. Targets: "
        "IMAGE:fu=F[:scene=S.toml][:mask=M.png] (fu=? fits the wetness; scene= gives that target "
        "its own camera and lights: several views; mask= fits only its white pixels).",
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
    _losses(f)
    b = sub.add_parser(
        "fit-batch",
        help="many independent fits (one per animal) as one batched solve",
        description="Fit every entry of a TOML manifest ([[fit]] name, scene, targets, truth) in "
        "one vmapped solve, sharded over all JAX devices; writes DIR/NAME/{params,report}.json "
        "and DIR/batch.json.",
    )
    b.add_argument("manifest", metavar="MANIFEST.toml")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    _common(b)
    d = b.add_argument_group("several processes or hosts (jax.distributed)")
    d.add_argument(
        "--distributed",
        action="store_true",
        help="join JAX's multi-process runtime from the cluster's environment (SLURM, MPI)",
    )
    d.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address")
    d.add_argument("--num-processes", type=int, metavar="N", help="processes in all")
    d.add_argument("--process-id", type=int, metavar="I", help="this process, 0 .. N-1")


def _losses(p) -> None:
    p.add_argument(
        "--target-kind",
        choices=("photo", "render"),
        default="photo",
        help="what the targets are, for the default free set: photo (default: anything the "
        "model did not render; frees the surface shadow, albedo and skin colours, the wet-skin "
        "factor) or render (a render of this model)",
    )
    p.add_argument(
        "--loss",
        choices=("l2", "huber", "cauchy"),
        help="least squares or a robust loss (by reweighting inside LM); default: huber for "
        "--target-kind photo, l2 for renders",
    )
    p.add_argument(
        "--robust-scale",
        type=float,
        metavar="D",
        help="the robust loss's scale in loss units (default: from the start's residuals)",
    )
    p.add_argument(
        "--blur",
        type=float,
        default=0.0,
        metavar="SIGMA",
        help="compare images blurred by a Gaussian of SIGMA pixels (default 0: none)",
    )
    p.add_argument(
        "--pool",
        type=int,
        choices=(1, 2, 4, 8),
        metavar="K",
        help="compare the mean residual of K x K pixel blocks (1, 2, 4 or 8) instead of single "
        "pixels: a strand texture averages out, and a step costs the same (not with --blur); "
        "default: 8 for --target-kind photo without --blur, else 1",
    )
    p.add_argument(
        "--texture-sigma",
        type=float,
        metavar="SIGMA",
        help="the scale in pixels of a texture the targets hold and the model does not draw "
        "(strands, glints): the fit solves a second time to meet each target's local mean "
        "colour, which that texture, compared pixel by pixel in CIELAB, pulls dark (needs "
        "the lab space; 0: off); default: 3 for --target-kind photo in the lab space, else 0",
    )
    p.add_argument(
        "--pyramid",
        type=int,
        default=1,
        metavar="LEVELS",
        help="fit coarse to fine over LEVELS halvings of the image (default 1: full size only)",
    )
    p.add_argument(
        "--prior",
        choices=("thesis", "none"),
        help="a prior on the wet / dry ratios of l, rb, Kd: the thesis' (Table 4.2), "
        "which gives a ratio the images do not determine its measured value and moves one they "
        "determine by little; default: thesis for --target-kind photo with --solver lm, else "
        "none (only with --solver lm)",
    )


def _common(p) -> None:
    p.add_argument(
        "--solver",
        default="lm",
        help="lm (Levenberg-Marquardt), lm-qr (optimistix's stock LM), gn, bfgs, gd, adam",
    )
    p.add_argument("--params", dest="free", help=_FIELDS_HELP)
    p.add_argument(
        "--start",
        metavar="JSON",
        help="starting parameters (default: WetDry.default()); a fit's params.json also gives "
        "its colour factors: the scene wears them, so the free factors start from them and the "
        "others keep them (params.json then carries both)",
    )
    p.add_argument(
        "--truth",
        metavar="JSON",
        help="true parameters, to report the parameter error (of the fur parameters only: the "
        "colour factors of a fit's params.json are not compared)",
    )
    p.add_argument("--max-steps", type=int, default=100, help="solver steps at most (default: 100)")
    p.add_argument(
        "--space",
        choices=("linear", "lab"),
        help="loss space: linear RGB or CIE L*a*b*/100 (perceptually even); default: lab for "
        "--target-kind photo, linear for renders",
    )
    add_compile_cache(p, " or keep the fit's compiled programs (~/.cache/jaxfur/programs)")
    add_max_pixels(p)
    add_asset_cache(p)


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
    import math

    parts = spec.split(":")
    opts = {}
    while len(parts) > 1 and _OPTION.match(parts[-1]):
        key, value = _OPTION.match(parts.pop()).groups()
        if key in opts:
            raise UsageError(f"--target {spec!r}: {key}= given twice")
        opts[key] = value
    if "fu" not in opts:
        raise UsageError(
            f"--target {spec!r}: expected IMAGE:fu=F (or fu=? to fit it, fu=?F to fit it from F), "
            "optionally :scene=S.toml"
        )
    value = opts["fu"]
    fit_fu = value.startswith("?")
    value = (value[1:] or "0.5") if fit_fu else value
    try:
        fu = float(value)
    except ValueError:
        raise UsageError(f"--target {spec!r}: fu must be a number") from None
    if not (math.isfinite(fu) and 0.0 <= fu <= 1.0):
        raise UsageError(f"--target {spec!r}: fu = {fu:g} is outside [0, 1]")
    image = ":".join(parts)
    if not image or any(opts.get(k) == "" for k in ("scene", "mask")):
        raise UsageError(f"--target {spec!r}: an empty file name")

    def resolve(path):
        return path if base is None or os.path.isabs(path) else os.path.join(base, path)

    scene, mask = opts.get("scene"), opts.get("mask")
    return Target(
        resolve(image),
        fu,
        fit_fu,
        resolve(scene) if scene else None,
        resolve(mask) if mask else None,
    )


def load_target(path: str, shape, where: str):
    """A target of the scene's ``shape`` ``(h, w)`` as a linear ``(3, h, w)`` float32 array
    (sRGB images are decoded; ``.npy`` files are linear); the size is checked before decoding."""
    from ..io._input import read_npy
    from ..scene._images import load_image

    h, w = shape
    if str(path).lower().endswith(".npy"):
        return read_npy(path, where, shape=(3, h, w))
    return load_image(path, colour=True, where=where, size=(w, h)).transpose(2, 0, 1).copy()


def load_mask(path: str, shape, where: str):
    """A mask image of ``shape`` ``(h, w)`` (any PNG/JPG; white = fit this pixel) as bool."""
    from ..scene._images import load_image

    h, w = shape
    img = load_image(path, colour=False, where=where, size=(w, h)).mean(axis=-1) > 0.5
    if not img.any():
        raise UsageError(f"{where} {path}: the mask is black everywhere: no pixel to fit")
    return img


def settings(args):
    """``(free, n_unknowns_of_free, start, truth, start_factors)`` from the common options,
    all checked (``start_factors``: the colour factors of ``--start``, or ``None``)."""
    from ..fitting._lm import SOLVERS
    from ..fitting._unknowns import FreeSetError, default_free, unknowns
    from ..model._params import WetDry
    from ..scene._params_file import load_fit_params, load_params

    if args.solver not in SOLVERS:
        raise UsageError(f"--solver {args.solver!r}: choose from {', '.join(SOLVERS)}")
    if not (1 <= args.max_steps <= 10_000):
        raise UsageError(f"--max-steps {args.max_steps}: expected 1 to 10000")
    kind = getattr(args, "target_kind", "render")  # fit-batch: renders (no colour factors)
    given = args.free is not None
    free = tuple(x.strip() for x in args.free.split(",")) if given else default_free(kind)
    if len(set(free)) != len(free):
        raise UsageError(f"--params {args.free}: a field is given twice")
    try:
        keys = unknowns(free)
    except FreeSetError as e:  # the library names its argument (free=); here it is --params
        raise params_error(e) from None
    start, start_factors = (
        load_fit_params(args.start, "--start")
        if args.start is not None
        else (WetDry.default(), None)
    )
    truth = load_params(args.truth, "--truth") if args.truth is not None else None
    return free, len(keys), start, truth, start_factors


def params_error(e) -> UsageError:
    """A ``FreeSetError`` of the library (``free=``) in the command line's words."""
    return UsageError(f"--params: {e.detail}")


def progress_bar_of(what: str, t0: float, batch: bool = False):
    """The progress callback of ``fit`` and ``fit_batch`` (one signature: ``step,
    max_steps, losses, n_done``) drawing one bar: the loss of one fit, or (``batch``) how
    many fits are done and the worst loss."""
    import numpy as np

    def progress(step, n, losses, done):
        check_interrupt()  # a safe point: between solver steps (before the bar is redrawn)
        losses = np.asarray(losses)
        if not batch:
            extra = f"loss {float(losses.reshape(-1)[0]):.3e}"
        else:
            extra = f"{done}/{losses.size} done, worst loss {float(np.max(losses)):.3e}"
        progress_bar(step, n, what, t0, extra)

    return progress


def command_line() -> str | None:
    return "jaxfur " + " ".join(sys.argv[1:]) if os.path.basename(sys.argv[0]) == "jaxfur" else None


def fit_factors(res, report: dict, start_factors, n_lights: int):
    """The colour factors ``params.json`` carries: the fit's, times those of ``--start``
    (the scene the fit saw wore them, so the fit's are relative to them). The report's
    ``factors`` and the factors' standard errors are made absolute alike (the start's are
    constants: a standard error scales with its factor), and ``start_factors`` records the
    start's.

    Arguments
    ---------
    res
        The ``FitResult``.
    report
        Its report (changed in place).
    start_factors
        ``--start``'s ``ColourFactors``, or ``None``.
    n_lights
        The scene's number of lights.

    Returns
    -------
    The ``ColourFactors`` for ``params.json``, or ``None`` (no factor fitted or given).
    """
    from ..fitting._fit import result_factors
    from ..fitting._unknowns import CHANNELS, Unknown

    fitted = result_factors(res, n_lights)
    if start_factors is None:
        return fitted
    report["start_factors"] = start_factors.to_dict()
    scale = {}
    for group in ("albedo", "skin"):
        for c, v in zip(CHANNELS, getattr(start_factors, group) or (1.0,) * 3):
            scale[Unknown.factor(group, c).name] = v
    for i, v in enumerate(start_factors.light_factors(n_lights)):
        scale[Unknown.light(i).name] = v
    # new dicts: the report's are the result's own (fitted_inputs reads res.factors)
    f = report["factors"] = dict(report.get("factors") or {})
    for group in ("albedo", "skin"):
        if group in f:
            f[group] = [
                x * scale[Unknown.factor(group, c).name] for x, c in zip(f[group], CHANNELS)
            ]
    for k in f:
        if k in scale:
            f[k] = f[k] * scale[k]
    for key in ("std_errors", "std_errors_sandwich"):
        if report.get(key) is not None:
            report[key] = {
                k: v * scale[k] if k in scale and v is not None else v
                for k, v in report[key].items()
            }
    return start_factors.then(fitted)


def write_fit(folder, name: str | None, res, report, factors=None) -> None:
    """``params.json`` (with the colour ``factors``, ``ColourFactors`` or ``None``, as its
    ``"factors"``) and the report, whether the fit converged or not: the report says which
    (``converged``, ``message``) and which parameters sit on a bound (``on_bounds``)."""
    from ..io._output import write_json

    sub = folder if name is None else type(folder)(os.path.join(folder.path, name), folder.flag)
    sub.create()
    params = res.params.to_dict()
    if factors is not None:
        params["factors"] = factors.to_dict()
    write_json(sub.file("params.json"), params)
    write_json(sub.file("report.json"), report)


ENV_KEEP_PROGRAMS = "JAXFUR_KEEP_PROGRAMS"  # 0: JAX's cache only (the test suite's choice)


def compile_cache(args) -> str | None:
    """JAX's persistent compilation cache on (``_util.jax_compile_cache``). Returns the
    folder the fit's own programs are kept in (``fitting._kept``: a warm fit does not trace
    them), or ``None`` when off (``--no-compile-cache``, or ``JAXFUR_KEEP_PROGRAMS=0``:
    JAX's cache only)."""
    from ..io._cache import user_cache

    if getattr(args, "no_compile_cache", False):
        return None
    keep = os.environ.get(ENV_KEEP_PROGRAMS, "1")
    if keep not in ("0", "1"):
        raise UsageError(f"{ENV_KEEP_PROGRAMS}={keep!r}: expected 0 (off) or 1 (on, the default)")
    jax_compile_cache(args)
    return user_cache() if keep == "1" else None


def diagnostics(folder, res, gbs, lights, images, masks) -> list:
    """Per target: ``residual_<i>.png`` (ΔE heat map), ``compare_<i>.png`` (reference |
    fit | ΔE) and the ΔE statistics per region (returned, for the report). ``gbs`` and
    ``lights`` are each target's view. The maps are computed here, one target after the
    other (on a thread each, two targets' NumPy work took about as long as in turn); each
    target's PNGs are encoded on two worker threads (PIL's encoder releases the GIL) while
    the next target's maps are computed, and the files are written here, in order."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from ..fitting._fit import fitted_inputs
    from ..fitting._regions import diagnose, heat
    from ..io._output import encode_image, write_encoded
    from ..model._colour import to_uint8
    from ..model._shading import shade

    def maps(i):
        g, li, target, m = gbs[i], lights[i], images[i], masks[i]
        g2, l2 = fitted_inputs(g, li, res)
        # the C kernel where it is built and in scope (no program to compile; the same
        # image as the JAX kernel's to float32 rounding: tests/model/test_native.py)
        fitted = np.asarray(shade(g2, res.params, l2, fu=res.fus[i], kernel="native"))
        obj = np.asarray(g.mask, bool) & np.asarray(m, bool)
        de, stats = diagnose(fitted, target, g.normal, obj, li)
        hm = heat(np.where(obj, de, 0), obj)
        row = np.concatenate([to_uint8(target), to_uint8(fitted), hm], axis=1)
        return {f"residual_{i}.png": hm, f"compare_{i}.png": row}, stats

    stats, encoding = [], []
    with ThreadPoolExecutor(max(1, min(2, os.cpu_count() or 1))) as pool:
        for i in range(len(images)):
            files, st = maps(i)
            stats.append(st)
            encoding += [
                (n, pool.submit(encode_image, folder.file(n), a, fast=True))
                for n, a in files.items()
            ]
        for name, future in encoding:
            write_encoded(folder.file(name), future.result())
    return stats


def _views(keys, gbs: dict, scenes: dict):
    """``(gbuffer, lights)`` of the targets' scenes: one view's, or stacked per target."""
    from ..fitting._residuals import stack_views

    if len(scenes) == 1:
        return gbs[keys[0]], scenes[keys[0]].lights
    try:
        return stack_views([gbs[k] for k in keys], [scenes[k].lights for k in keys])
    except ValueError as e:
        raise UsageError(f"--target ... :scene=: {e}") from None


def _checked(call, *args, **kwargs):
    """``call(*args, **kwargs)`` (``fit``, ``compile_fit``), their input errors as the
    command line's."""
    from ..fitting._unknowns import FreeSetError
    from ..io._errors import InputError

    try:
        return call(*args, **kwargs)
    except FreeSetError as e:  # e.g. light[3] of a scene with 2 lights
        raise params_error(e) from None
    except ValueError as e:  # fit's own checks of its inputs, made before it solves
        raise InputError(str(e)) from None


def fit_command(args) -> int:
    import numpy as np

    from ..fitting._fit import compile_fit, fit
    from ..fitting._kept import keeping_programs
    from ..fitting._residuals import loss_space
    from ..io._budget import check_memory, fit_bytes, max_pixels_override
    from ..io._errors import InputError
    from ..io._input import current_inputs
    from ..io._output import check_outputs, output_folder
    from ..render._render import placeholder_gbuffer, scene_gbuffer
    from ..scene._file import load_scene
    from ._plot import loss_plot
    from ._util import gl_max_texture

    targets = [parse_target(s) for s in args.target]
    per_target = [f"{n}_{i}.png" for i in range(len(targets)) for n in ("residual", "compare")]
    folder = output_folder(args.out, "--out", FIT_FILES + tuple(per_target))
    free, n_free, start, truth, start_factors = settings(args)
    for flag, v, ok in (
        ("--blur", args.blur, args.blur >= 0),
        (
            "--texture-sigma",
            args.texture_sigma,
            args.texture_sigma is None or 0 <= args.texture_sigma < math.inf,
        ),
        ("--pyramid", args.pyramid, 1 <= args.pyramid <= 8),
        ("--robust-scale", args.robust_scale, args.robust_scale is None or args.robust_scale > 0),
    ):
        if not ok:
            raise UsageError(
                f"{flag} {v}: expected a value > 0 (--blur and --texture-sigma >= 0, "
                "--pyramid 1 to 8)"
            )
    if args.pool is not None and args.pool > 1 and args.blur > 0:
        raise UsageError(f"--pool {args.pool} with --blur {args.blur}: choose one way to average")
    if args.prior == "thesis" and args.solver != "lm":
        raise UsageError(f"--prior thesis with --solver {args.solver}: only --solver lm has one")
    space = loss_space(args.space, args.target_kind)
    if args.texture_sigma is not None and args.texture_sigma > 0 and space != "lab":
        raise UsageError(
            f"--texture-sigma {args.texture_sigma} needs the lab loss space (the loss space is "
            f"{space}): it corrects CIELAB's curvature; in linear RGB a texture averages out"
        )
    kept = compile_cache(args)
    mp, max_texture = max_pixels_override(args.max_pixels), gl_max_texture()
    keys = [t.scene or args.scene for t in targets]
    # the start (not the scenes' own [fur]) is the fit's fur; the scenes wear its factors
    fur = (start, start_factors)
    # with kept programs, first without the built-in mesh's textures and maps baked (the
    # camera, lights and layout are the same), so the fit's programs compile while the
    # real scenes are baked and rendered (fitting.compile_fit)
    ahead = kept is not None and args.pyramid == 1
    planned = {
        k: load_scene(k, max_pixels=mp, max_side=max_texture, fur=fur, bake=not ahead)
        for k in dict.fromkeys(keys)
    }
    shape = {k: (s.camera.height, s.camera.width) for k, s in planned.items()}
    if len(set(shape.values())) > 1:
        sizes = ", ".join(f"{k or 'default'}: {w}x{h}" for k, (h, w) in shape.items())
        raise UsageError(
            f"--target: every view must have the same image size to share one fit ({sizes})"
        )
    images = np.stack([load_target(t.image, shape[k], "--target") for t, k in zip(targets, keys)])
    use_mask = args.mask is not None or any(t.mask for t in targets)
    masks = []
    for t, k in zip(targets, keys):
        path = t.mask or args.mask
        where = "--target ...:mask=" if t.mask else "--mask"
        masks.append(load_mask(path, shape[k], where) if path else np.ones(shape[k], bool))
    check_outputs([folder], current_inputs())
    h, w = shape[keys[0]]
    n_unknowns = n_free + sum(t.fit_fu for t in targets)
    check_memory(
        fit_bytes(h * w, len(targets), n_unknowns),
        f"fit of {len(targets)} target(s) {w}x{h} with {n_unknowns} unknowns",
        "the scene's camera size, the number of targets or of --params fields",
    )
    fus = [t.fu for t in targets]
    options = dict(
        solver=args.solver,
        fit_fu=[t.fit_fu for t in targets],
        space=args.space,
        mask=np.stack(masks) if use_mask else None,
        loss=args.loss,
        robust_scale=args.robust_scale,
        blur=args.blur,
        pool=args.pool,
        texture_sigma=args.texture_sigma,
        target_kind=args.target_kind,
    )
    with keeping_programs(kept):
        scenes = planned
        if ahead:  # the fit's programs compile on threads while the data are made
            like = {k: placeholder_gbuffer(s) for k, s in planned.items()}
            gb, lights = _views(keys, like, planned)
            _checked(compile_fit, gb, lights, images, fus, start, free, **options)
            scenes = {
                k: load_scene(k, max_pixels=mp, max_side=max_texture, fur=fur) for k in planned
            }
        gbs = {k: scene_gbuffer(s) for k, s in scenes.items()}
        for t, k, m in zip(targets, keys, masks):
            if not (np.asarray(gbs[k].mask) & m).any():
                raise InputError(
                    f"--target {t.image}: no pixel to fit (the scene {k or 'default'} "
                    "shows no fur there, or the mask leaves out all of it)"
                )
        gb, lights = _views(keys, gbs, scenes)
        progress = progress_bar_of(f"fit [{args.solver}]", time.perf_counter())
        res = _checked(
            fit,
            gb,
            lights,
            images,
            fus,
            start,
            free,
            max_steps=args.max_steps,
            progress=progress,
            pyramid=args.pyramid,
            prior=args.prior,
            **options,
        )
    if res.steps < args.max_steps:
        print(file=sys.stderr)
    report = res.report(truth)
    report["solver"] = args.solver
    report["space"] = res.options["space"]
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
    report["command"] = command_line()
    factors = fit_factors(res, report, start_factors, len(scenes[keys[0]].lights))
    with writing_outputs():  # params, report, plots: all or nothing
        folder.create()
        view = [gbs[k] for k in keys]
        light_sets = [scenes[k].lights for k in keys]
        report["regions"] = diagnostics(folder, res, view, light_sets, images, masks)
        write_fit(folder, None, res, report, factors)
        loss_plot(res.history, folder.file("loss.png"), title=f"{args.solver}")
    passes = res.options.get("texture_passes") or []
    solves = (
        f" in two solves ({'+'.join(str(p['steps']) for p in passes)}: the second sees through "
        f"a texture of {res.options['texture_sigma']:g} px, --texture-sigma)"
        if len(passes) == 2
        else ""
    )
    print(
        f"{res.message}: loss {res.loss:.3e} after {res.steps} steps{solves} "
        f"(compile {res.compile_s:.2f} s, run {res.run_s:.2f} s); wrote {args.out}"
    )
    for line in res.undetermined:
        print(f"  not determined: {line}")
    return 0 if res.converged else 1


def fit_batch_command(args) -> int:
    from ._batch import fit_batch_command as run

    return run(args)
