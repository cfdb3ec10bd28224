"""Command line: ``jaxfur render | parity | animate | preview | fit | calibrate``.

JAX is imported only after the arguments are parsed, so ``--help`` is instant and
``XLA_FLAGS`` (which must be set before JAX initialises) can still be chosen here.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def _progress(i: int, n: int, what: str, t0: float) -> None:
    if n > 1:
        done = int(30 * (i + 1) / n)
        print(f"\r{what} [{'#' * done}{'.' * (30 - done)}] {i + 1}/{n} {time.perf_counter() - t0:.1f}s",
              end="\n" if i + 1 == n else "", file=sys.stderr, flush=True)  # fmt: skip


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", metavar="TOML", help="scene file (default: the built-in wet dog)")
    p.add_argument("--fu", type=float, help="global wetness in [0, 1] (default: the scene's)")
    p.add_argument("--drying", action="store_true", help="drive the drying map (or the inverted wetness map)")
    p.add_argument("--ssaa", type=int, default=1, choices=(1, 2, 4, 8), help="samples per pixel axis")
    p.add_argument("--preset", help="override the scene's fur preset")
    p.add_argument("--params", metavar="JSON", help="override the scene's fur with a dry/wet parameter JSON")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jaxfur", description="Dry and Wet Fake Fur shading in JAX, with a GLSL twin.")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene to a PNG", description="Render a scene (default: the built-in wet dog) to an sRGB PNG.")
    _scene_args(r)
    r.add_argument("--backend", choices=("jax", "gl"), default="jax")
    r.add_argument("--out", default="fur.png", help="output PNG path (default: fur.png)")
    r.add_argument("--linear", metavar="NPY", help="also write the linear float32 (3, h, w) image as .npy")
    r.add_argument("--strip", type=int, metavar="N", help="render N wetness levels from dry to wet side by side")
    r.add_argument("--analytic", choices=("sphere", "patch"), help="render an analytic scene instead of a mesh")
    r.add_argument("--width", type=int, help="image width (overrides the camera)")
    r.add_argument("--height", type=int, help="image height (overrides the camera)")
    r.add_argument("--wetness-map", choices=("height",), help="analytic scenes: 'height' wets the top first")
    r.add_argument("--tangent-map", action="store_true", help="analytic scenes: a synthetic dynamic tangent map")
    r.add_argument("--float64", action="store_true", help="shade in float64 (JAX backend, reference precision)")
    r.add_argument("--list-presets", action="store_true", help="print the preset names and exit")
    p = sub.add_parser("parity", help="GLSL against JAX on the same G-buffer", description="Render a scene through GLSL and through JAX on the GL G-buffer; print the max/mean abs error and the share of pixels over 1e-4.")
    _scene_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON object")
    a = sub.add_parser("animate", help="a wetting or drying sequence as a GIF and a contact sheet", description="Render the wetting (or drying) sequence of a scene to a GIF, plus a contact sheet with the difference images against the first frame (thesis Figs. 4.4, 4.7).")
    _scene_args(a)
    a.add_argument("--frames", type=int, default=8)
    a.add_argument("--backend", choices=("jax", "gl"), default="gl")
    a.add_argument("--out", default="wetting.gif")
    a.add_argument("--sheet", help="contact sheet PNG (default: OUT with _sheet.png)")
    v = sub.add_parser("preview", help="the interactive window (or headless frames with --offscreen)",
                       description="An interactive GLFW window: Up/Down wetness, D drying, Left/Right orbit, P next preset, "
                       "S screenshot, Esc quit; fps in the title. With --offscreen --frames N: N frames headless, prints fps=<number>.")  # fmt: skip
    _scene_args(v)
    v.add_argument("--offscreen", action="store_true", help="render headless (EGL) and print fps")
    v.add_argument("--frames", type=int, help="render this many frames (offscreen: default 60), then stop")
    f = sub.add_parser("fit", help="fit dry/wet fur parameters to target images",
                       description="Fit FurParams fields (dry and wet, tied where the SPEC shares them) to target images "
                       "of the scene's view; writes params.json, report.json and loss.png into --out.")  # fmt: skip
    f.add_argument("--scene", metavar="TOML", help="scene whose G-buffer and lights the targets show (default: the built-in dog)")
    f.add_argument("--target", action="append", required=True, metavar="IMG:fu=F",
                   help="a target image (PNG/JPG sRGB, or .npy linear (3, h, w)) and its wetness; fu=? fits it; repeatable")  # fmt: skip
    f.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    f.add_argument("--solver", default="lm", help="lm (Levenberg-Marquardt), gn (Gauss-Newton), bfgs, gd, adam")
    f.add_argument("--params", dest="free", help="comma-separated fields to fit (default: l,rb,Kd,Ks,p,rho_reflect,rho_transmit,D)")
    f.add_argument("--start", metavar="JSON", help="starting parameters (default: WetDry.default())")
    f.add_argument("--truth", metavar="JSON", help="true parameters, to report the parameter error")
    f.add_argument("--max-steps", type=int, default=100)
    c = sub.add_parser("calibrate", help="dry/wet parameters from two photographs (thesis 4.1)",
                       description="CIELAB medians (diffuse) and grey means (specular) of user-chosen patches of a dry "
                       "and a wet photograph of the same animal -> a dry/wet parameter JSON (SPEC 5.3).")  # fmt: skip
    c.add_argument("--dry", required=True, help="photograph of the dry animal")
    c.add_argument("--wet", required=True, help="photograph of the wet animal")
    c.add_argument("--box", action="append", required=True, metavar="X0,Y0,X1,Y1", help="a diffuse patch in pixels (repeatable)")
    c.add_argument("--spec-box", action="append", metavar="X0,Y0,X1,Y1", help="a specular patch (default: the --box patches)")
    c.add_argument("--base", default="brown_dachshund", help="preset whose other values the result keeps")
    c.add_argument("--out", default="params.json", help="output parameter JSON")
    return ap


def _check_out(path, flag):
    if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise UsageError(f"{flag} {path}: directory does not exist")


def _load(args):
    from .params import WetDry
    from .presets import preset
    from .scene import load_scene

    if args.fu is not None and not (0.0 <= args.fu <= 1.0):
        raise UsageError(f"--fu {args.fu} is outside [0, 1] (0 = dry, 1 = fully wet)")
    scene = load_scene(args.scene)
    if args.params:
        scene.fur = WetDry.load(args.params)
    elif args.preset:
        scene.fur = preset(args.preset)
    return scene


def _render(args) -> int:
    import jax

    if args.float64:
        if args.backend == "gl":
            raise UsageError("--float64 applies to the JAX backend")
        jax.config.update("jax_enable_x64", True)  # entry point, not library code
    import numpy as np

    from . import PRESETS, save_npy, save_png

    if args.list_presets:
        print("\n".join(PRESETS))
        return 0
    for v, flag in ((args.width, "--width"), (args.height, "--height")):
        if v is not None and not (1 <= v <= 8192):
            raise UsageError(f"{flag} {v}: expected 1 to 8192 pixels")
    if args.strip is not None and not (2 <= args.strip <= 16):
        raise UsageError(f"--strip {args.strip}: expected 2 to 16 wetness levels")
    _check_out(args.out, "--out")
    _check_out(args.linear, "--linear")
    t0 = time.perf_counter()
    if args.analytic:
        render_one, fu0 = _analytic(args), 0.0
    else:
        render_one, fu0 = _mesh(args)
    base = args.fu if args.fu is not None else fu0
    levels = [base] if args.strip is None else list(np.linspace(0.0, 1.0, args.strip))
    images = []
    for i, fu in enumerate(levels):
        images.append(render_one(float(fu)))
        _progress(i, len(levels), "rendering", t0)
    out = np.concatenate(images, axis=2)
    if not np.isfinite(out).all():
        raise RuntimeError("shading produced non-finite values (please report this with the command line)")
    save_png(args.out, out)
    if args.linear:
        save_npy(args.linear, out)
    h, w = out.shape[1:]
    print(f"wrote {args.out} ({w}x{h}, {len(levels)} wetness level(s), {args.backend}, {time.perf_counter() - t0:.2f} s)")
    return 0


def _analytic(args):
    import jax.numpy as jnp

    from . import PRESET_ALBEDO, WetDry, analytic_scene, preset
    from .render import downsample, shade_with

    params = WetDry.load(args.params) if args.params else preset(args.preset or "brown_dachshund")
    w = args.width or 512
    scene = analytic_scene(
        args.analytic, w * args.ssaa, (args.height or w) * args.ssaa,
        albedo=PRESET_ALBEDO.get(args.preset or "brown_dachshund", PRESET_ALBEDO["brown_dachshund"]),
        wetness=args.wetness_map, tangent_map=args.tangent_map, dtype=jnp.float64 if args.float64 else jnp.float32,
    )  # fmt: skip

    def one(fu):
        return downsample(shade_with(args.backend, scene.gbuffer, params, scene.lights, fu, args.drying), args.ssaa)

    return one


def _mesh(args):
    import dataclasses

    from .render import downsample, scene_gbuffer, shade_gbuffer

    scene = _load(args)
    if args.width or args.height:
        scene.camera = dataclasses.replace(scene.camera, width=args.width or scene.camera.width, height=args.height or scene.camera.height)
    gb = scene_gbuffer(scene, args.ssaa)
    if args.float64:
        import jax.numpy as jnp

        gb = gb.astype(jnp.float64)
    return (lambda fu: downsample(shade_gbuffer(gb, scene, args.backend, fu, args.drying), args.ssaa)), scene.fu


def _parity(args) -> int:
    from .render import parity

    scene = _load(args)
    res = parity(scene, fu=args.fu, drying=args.drying, ssaa=args.ssaa)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"max abs error {res['max_abs_error']:.3e}, mean abs error {res['mean_abs_error']:.3e}, "
              f"pixels over 1e-4: {100 * res['frac_over_1e-4']:.3f} %")  # fmt: skip
    return 0


def _animate(args) -> int:
    import numpy as np

    from ._io import write_atomic
    from .colour import to_uint8
    from .render import downsample, scene_gbuffer, shade_gbuffer

    if not (2 <= args.frames <= 240):
        raise UsageError(f"--frames {args.frames}: expected 2 to 240")
    sheet = args.sheet or os.path.splitext(args.out)[0] + "_sheet.png"
    _check_out(args.out, "--out")
    _check_out(sheet, "--sheet")
    scene = _load(args)
    gb = scene_gbuffer(scene, args.ssaa)
    levels = np.linspace(0.0, 1.0, args.frames)
    if args.drying:
        levels = levels[::-1]  # from soaked to dry
    t0 = time.perf_counter()
    frames = []
    for i, fu in enumerate(levels):
        frames.append(downsample(shade_gbuffer(gb, scene, args.backend, float(fu), args.drying), args.ssaa))
        _progress(i, len(levels), "animating", t0)
    from PIL import Image

    pics = [Image.fromarray(to_uint8(f)) for f in frames]
    write_atomic(args.out, lambda tmp: pics[0].save(tmp, format="GIF", save_all=True, append_images=pics[1:], duration=150, loop=0))
    # contact sheet: frames on top, |frame - first| x 4 below (the thesis' difference images)
    diffs = [np.clip(4 * np.abs(f - frames[0]), 0, 1) for f in frames]
    top, bottom = np.concatenate(frames, axis=2), np.concatenate(diffs, axis=2)
    grid = Image.fromarray(to_uint8(np.concatenate([top, bottom], axis=1)))
    write_atomic(sheet, lambda tmp: grid.save(tmp, format="PNG"))
    print(f"wrote {args.out} ({len(frames)} frames) and {sheet}")
    return 0


def _preview(args) -> int:
    from .preview import offscreen_fps, run_window

    if args.frames is not None and not (1 <= args.frames <= 100_000):
        raise UsageError(f"--frames {args.frames}: expected 1 to 100000")
    scene = _load(args)
    if args.fu is not None:
        scene.fu = args.fu
    if args.offscreen:
        fps = offscreen_fps(scene, args.frames or 60, ssaa=args.ssaa, drying=args.drying)
    else:
        fps = run_window(scene, ssaa=args.ssaa, drying=args.drying, max_frames=args.frames)
    print(f"fps={fps:.1f}")
    return 0


def _targets(specs, shape):
    import numpy as np

    from .colour import srgb_decode
    from .scene import load_image

    images, fus, free_fu = [], [], []
    for spec in specs:
        path, sep, rest = spec.rpartition(":")
        if not sep or not rest.startswith("fu="):
            raise UsageError(f"--target {spec!r}: expected IMAGE:fu=F (or fu=? to fit it, fu=?F to fit it from F)")
        value = rest[3:]
        free_fu.append(value.startswith("?"))
        value = value[1:] or "0.5" if value.startswith("?") else value
        try:
            fu = float(value)
        except ValueError:
            raise UsageError(f"--target {spec!r}: fu must be a number") from None
        if not (0.0 <= fu <= 1.0):
            raise UsageError(f"--target {spec!r}: fu = {fu:g} is outside [0, 1]")
        if path.endswith(".npy"):
            try:
                img = np.load(path).astype(np.float32)
            except (OSError, ValueError) as e:
                raise UsageError(f"--target {path}: cannot read ({e})") from None
            if img.ndim != 3 or img.shape[0] != 3:
                raise UsageError(f"--target {path}: expected a (3, h, w) linear image, got shape {img.shape}")
            if not np.isfinite(img).all():
                raise UsageError(f"--target {path}: {int((~np.isfinite(img)).sum())} NaN/Inf values")
        else:
            img = np.asarray(srgb_decode(load_image(path, colour=False, where=f"--target {path}").transpose(2, 0, 1)))
        if img.shape[1:] != shape:
            raise UsageError(f"--target {path}: image is {img.shape[2]}x{img.shape[1]}, the scene renders {shape[1]}x{shape[0]}")
        images.append(img)
        fus.append(fu)
    return np.stack(images), fus, free_fu


def _fit(args) -> int:
    import json as _json
    import os as _os

    from ._io import write_atomic
    from .fit import DEFAULT_FREE, fit, loss_plot
    from .params import WetDry
    from .render import scene_gbuffer
    from .scene import load_scene

    scene = load_scene(args.scene)
    gb = scene_gbuffer(scene)
    targets, fus, free_fu = _targets(args.target, gb.shape)
    free = tuple(x.strip() for x in args.free.split(",")) if args.free else DEFAULT_FREE
    start = WetDry.load(args.start) if args.start else WetDry.default()
    truth = WetDry.load(args.truth) if args.truth else None
    if not (1 <= args.max_steps <= 10_000):
        raise UsageError(f"--max-steps {args.max_steps}: expected 1 to 10000")
    _os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()

    def progress(i, loss):
        print(f"\rfit [{args.solver}] evaluation {i}: loss {loss:.3e}  {time.perf_counter() - t0:.1f}s", end="", file=sys.stderr, flush=True)

    res = fit(gb, scene.lights, targets, fus, start, free, solver=args.solver, max_steps=args.max_steps, progress=progress,
              fit_fu=free_fu)  # fmt: skip
    print(file=sys.stderr)
    report = res.report(truth)
    report["command"] = "jaxfur " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("jaxfur") else None
    write_atomic(_os.path.join(args.out, "report.json"), lambda tmp: open(tmp, "w").write(_json.dumps(report, indent=2) + "\n"))
    loss_plot(res.history, _os.path.join(args.out, "loss.png"), title=f"{args.solver}")
    if res.converged:
        res.params.save(_os.path.join(args.out, "params.json"))
    print(f"{res.message}: loss {res.loss:.3e} after {res.steps} steps (compile {res.compile_s:.2f} s, run {res.run_s:.2f} s); wrote {args.out}")
    for line in res.undetermined:
        print(f"  not determined: {line}")
    return 0 if res.converged else 1


def _boxes(specs, flag):
    out = []
    for spec in specs or []:
        try:
            x0, y0, x1, y1 = (int(v) for v in spec.split(","))
        except ValueError:
            raise UsageError(f"{flag} {spec!r}: expected four integers X0,Y0,X1,Y1") from None
        out.append((x0, y0, x1, y1))
    return out


def _calibrate(args) -> int:
    from .calibrate import calibrate
    from .presets import preset
    from .scene import load_image

    _check_out(args.out, "--out")
    dry = load_image(args.dry, colour=False, where="--dry")
    wet = load_image(args.wet, colour=False, where="--wet")
    c = calibrate(dry, wet, _boxes(args.box, "--box"), _boxes(args.spec_box, "--spec-box") or None, base=preset(args.base))
    c.params.save(args.out)
    print(f"diffuse: median L* {c.L_dry_median:.2f} -> {c.L_wet_median:.2f} ({-100 * c.delta_diffuse:+.1f} %), "
          f"Kd_wet = {float(c.params.wet.Kd):.3f}")  # fmt: skip
    print(f"specular: mean grey L* {c.L_dry_grey_mean:.2f} -> {c.L_wet_grey_mean:.2f} ({100 * c.delta_specular:+.1f} %), "
          f"Ks_wet = {float(c.params.wet.Ks):.3f}")  # fmt: skip
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .gl.context import GLUnavailableError

    try:
        commands = {"render": _render, "parity": _parity, "animate": _animate, "preview": _preview, "calibrate": _calibrate, "fit": _fit}
        return commands[args.command](args)
    except (UsageError, ValueError, GLUnavailableError) as e:
        print(f"jaxfur {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
