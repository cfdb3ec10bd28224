"""Command line: ``jaxfur render | parity | animate | preview | fit | fit-batch | calibrate``.

JAX is imported only after the arguments are parsed, so ``--help`` is instant and
``XLA_FLAGS`` (which must be set before JAX initialises) can still be chosen here.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from . import _fit as cli_fit
from ._util import UsageError, progress_bar
from ._util import check_out as _check_out


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", metavar="TOML", help="scene file (default: the built-in wet dog)")
    p.add_argument("--fu", type=float, help="global wetness in [0, 1] (default: the scene's)")
    p.add_argument(
        "--drying", action="store_true", help="drive the drying map (or the inverted wetness map)"
    )
    p.add_argument(
        "--ssaa", type=int, default=1, choices=(1, 2, 4, 8), help="samples per pixel axis"
    )
    p.add_argument("--preset", help="override the scene's fur preset")
    p.add_argument(
        "--params", metavar="JSON", help="override the scene's fur with a dry/wet parameter JSON"
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxfur", description="Dry and Wet Fake Fur shading in JAX, with a GLSL twin."
    )
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "render",
        help="render a scene to a PNG",
        description="Render a scene (default: the built-in wet dog) to an sRGB PNG.",
    )
    _scene_args(r)
    r.add_argument("--backend", choices=("jax", "gl"), default="jax")
    r.add_argument("--out", default="fur.png", help="output PNG path (default: fur.png)")
    r.add_argument(
        "--linear", metavar="NPY", help="also write the linear float32 (3, h, w) image as .npy"
    )
    r.add_argument(
        "--strip",
        type=int,
        metavar="N",
        help="render N wetness levels from dry to wet side by side",
    )
    r.add_argument(
        "--analytic", choices=("sphere", "patch"), help="render an analytic scene instead of a mesh"
    )
    r.add_argument("--width", type=int, help="image width (overrides the camera)")
    r.add_argument("--height", type=int, help="image height (overrides the camera)")
    r.add_argument(
        "--wetness-map", choices=("height",), help="analytic scenes: 'height' wets the top first"
    )
    r.add_argument(
        "--tangent-map",
        action="store_true",
        help="analytic scenes: a synthetic dynamic tangent map",
    )
    r.add_argument(
        "--float64", action="store_true", help="shade in float64 (JAX backend, reference precision)"
    )
    r.add_argument("--list-presets", action="store_true", help="print the preset names and exit")
    p = sub.add_parser(
        "parity",
        help="GLSL against JAX on the same G-buffer",
        description="Render a scene through GLSL and through JAX on the GL G-buffer; print the max/mean abs error and the share of pixels over 1e-4.",
    )
    _scene_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON object")
    a = sub.add_parser(
        "animate",
        help="a wetting or drying sequence as a GIF and a contact sheet",
        description="Render the wetting (or drying) sequence of a scene to a GIF, plus a contact sheet with the difference images against the first frame (thesis Figs. 4.4, 4.7).",
    )
    _scene_args(a)
    a.add_argument("--frames", type=int, default=8)
    a.add_argument("--backend", choices=("jax", "gl"), default="gl")
    a.add_argument("--out", default="wetting.gif")
    a.add_argument("--sheet", help="contact sheet PNG (default: OUT with _sheet.png)")
    v = sub.add_parser(
        "preview",
        help="the interactive window (or headless frames with --offscreen)",
        description="An interactive GLFW window: Up/Down wetness, D drying, Left/Right orbit, P next preset, "
        "S screenshot, Esc quit; fps in the title. With --offscreen --frames N: N frames headless, prints fps=<number>.",
    )
    _scene_args(v)
    v.add_argument("--offscreen", action="store_true", help="render headless (EGL) and print fps")
    v.add_argument(
        "--frames", type=int, help="render this many frames (offscreen: default 60), then stop"
    )
    cli_fit.add_parsers(sub)
    c = sub.add_parser(
        "calibrate",
        help="dry/wet parameters from two photographs (thesis 4.1)",
        description="CIELAB medians (diffuse) and grey means (specular) of user-chosen patches of a dry "
        "and a wet photograph of the same animal -> a dry/wet parameter JSON (SPEC 5.3).",
    )
    c.add_argument("--dry", required=True, help="photograph of the dry animal")
    c.add_argument("--wet", required=True, help="photograph of the wet animal")
    c.add_argument(
        "--box",
        action="append",
        required=True,
        metavar="X0,Y0,X1,Y1",
        help="a diffuse patch in pixels (repeatable)",
    )
    c.add_argument(
        "--spec-box",
        action="append",
        metavar="X0,Y0,X1,Y1",
        help="a specular patch (default: the --box patches)",
    )
    c.add_argument(
        "--base", default="brown_dachshund", help="preset whose other values the result keeps"
    )
    c.add_argument("--out", default="params.json", help="output parameter JSON")
    return ap


def _load(args):
    from ..model._params import WetDry
    from ..model._presets import preset
    from ..scene._file import load_scene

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

    from ..model._presets import PRESETS
    from ..scene._images import save_npy, save_png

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
        progress_bar(i + 1, len(levels), "rendering", t0)
    out = np.concatenate(images, axis=2)
    if not np.isfinite(out).all():
        raise RuntimeError(
            "shading produced non-finite values (please report this with the command line)"
        )
    save_png(args.out, out)
    if args.linear:
        save_npy(args.linear, out)
    h, w = out.shape[1:]
    print(
        f"wrote {args.out} ({w}x{h}, {len(levels)} wetness level(s), {args.backend}, {time.perf_counter() - t0:.2f} s)"
    )
    return 0


def _analytic(args):
    import jax.numpy as jnp

    from ..model._params import WetDry
    from ..model._presets import PRESET_ALBEDO, preset
    from ..render._render import downsample, shade_with
    from ..scene._analytic import analytic_scene

    params = WetDry.load(args.params) if args.params else preset(args.preset or "brown_dachshund")
    w = args.width or 512
    scene = analytic_scene(
        args.analytic,
        w * args.ssaa,
        (args.height or w) * args.ssaa,
        albedo=PRESET_ALBEDO.get(
            args.preset or "brown_dachshund", PRESET_ALBEDO["brown_dachshund"]
        ),
        wetness=args.wetness_map,
        tangent_map=args.tangent_map,
        dtype=jnp.float64 if args.float64 else jnp.float32,
    )

    def one(fu):
        return downsample(
            shade_with(args.backend, scene.gbuffer, params, scene.lights, fu, args.drying),
            args.ssaa,
        )

    return one


def _mesh(args):
    import dataclasses

    from ..render._render import downsample, scene_gbuffer, shade_gbuffer

    scene = _load(args)
    if args.width or args.height:
        scene.camera = dataclasses.replace(
            scene.camera,
            width=args.width or scene.camera.width,
            height=args.height or scene.camera.height,
        )
    gb = scene_gbuffer(scene, args.ssaa)
    if args.float64:
        import jax.numpy as jnp

        gb = gb.astype(jnp.float64)
    return (
        lambda fu: downsample(shade_gbuffer(gb, scene, args.backend, fu, args.drying), args.ssaa)
    ), scene.fu


def _parity(args) -> int:
    from ..render._render import parity

    scene = _load(args)
    res = parity(scene, fu=args.fu, drying=args.drying, ssaa=args.ssaa)
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"max abs error {res['max_abs_error']:.3e}, mean abs error {res['mean_abs_error']:.3e}, "
            f"pixels over 1e-4: {100 * res['frac_over_1e-4']:.3f} %"
        )
    return 0


def _animate(args) -> int:
    import numpy as np

    from ..io._atomic import write_atomic
    from ..model._colour import to_uint8
    from ..render._render import downsample, scene_gbuffer, shade_gbuffer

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
        frames.append(
            downsample(shade_gbuffer(gb, scene, args.backend, float(fu), args.drying), args.ssaa)
        )
        progress_bar(i + 1, len(levels), "animating", t0)
    from PIL import Image

    pics = [Image.fromarray(to_uint8(f)) for f in frames]
    write_atomic(
        args.out,
        lambda tmp: pics[0].save(
            tmp, format="GIF", save_all=True, append_images=pics[1:], duration=150, loop=0
        ),
    )
    # contact sheet: frames on top, |frame - first| x 4 below (the thesis' difference images)
    diffs = [np.clip(4 * np.abs(f - frames[0]), 0, 1) for f in frames]
    top, bottom = np.concatenate(frames, axis=2), np.concatenate(diffs, axis=2)
    grid = Image.fromarray(to_uint8(np.concatenate([top, bottom], axis=1)))
    write_atomic(sheet, lambda tmp: grid.save(tmp, format="PNG"))
    print(f"wrote {args.out} ({len(frames)} frames) and {sheet}")
    return 0


def _preview(args) -> int:
    from ._preview import offscreen_fps, run_window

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
    from ..fitting._calibrate import calibrate
    from ..model._presets import preset
    from ..scene._images import load_image

    _check_out(args.out, "--out")
    dry = load_image(args.dry, colour=False, where="--dry")
    wet = load_image(args.wet, colour=False, where="--wet")
    c = calibrate(
        dry,
        wet,
        _boxes(args.box, "--box"),
        _boxes(args.spec_box, "--spec-box") or None,
        base=preset(args.base),
    )
    c.params.save(args.out)
    print(
        f"diffuse: median L* {c.L_dry_median:.2f} -> {c.L_wet_median:.2f} ({-100 * c.delta_diffuse:+.1f} %), "
        f"Kd_wet = {float(c.params.wet.Kd):.3f}"
    )
    print(
        f"specular: mean grey L* {c.L_dry_grey_mean:.2f} -> {c.L_wet_grey_mean:.2f} ({100 * c.delta_specular:+.1f} %), "
        f"Ks_wet = {float(c.params.wet.Ks):.3f}"
    )
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from ..gl._context import GLUnavailableError

    try:
        commands = {
            "render": _render,
            "parity": _parity,
            "animate": _animate,
            "preview": _preview,
            "calibrate": _calibrate,
            "fit": cli_fit.fit_command,
            "fit-batch": cli_fit.fit_batch_command,
        }
        return commands[args.command](args)
    except (UsageError, ValueError, GLUnavailableError) as e:
        print(f"jaxfur {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
