"""Command line: ``jaxfur render | parity | animate | preview | fit | fit-batch | calibrate``.

JAX is imported only after the arguments are parsed, so ``--help`` is instant and
``XLA_FLAGS`` (which must be set before JAX initialises) can still be chosen here.

Bad input of any kind (``jaxfur.io.InputError``: options, files, keys, values, outputs,
budgets; and ``GLUnavailableError``) is one line on stderr and exit code 2; Ctrl-C is one
line and exit code 130. Every file read is logged (``io.recording_inputs``) so that no
output can overwrite an input.
"""

# jax, numpy, PIL and the subpackages are imported inside the commands: --help imports no JAX.
from __future__ import annotations

import sys
from typing import NoReturn

from . import _fit as cli_fit
from ._util import (
    ArgumentParser,
    UsageError,
    VersionAction,
    add_asset_cache,
    add_compile_cache,
    add_max_pixels,
)


def _scene_args(p) -> None:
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
    add_max_pixels(p)
    add_asset_cache(p)
    add_compile_cache(p)


def _parser() -> ArgumentParser:
    ap = ArgumentParser(
        prog="jaxfur", description="Dry and Wet Fake Fur shading in JAX, with a GLSL twin."
    )
    ap.add_argument("--version", action=VersionAction)
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "render",
        help="render a scene to an image",
        description="Render a scene (default: the built-in wet dog) to an 8-bit sRGB image; the "
        "extension of --out decides the format (.png, .jpg, .tif).",
    )
    _scene_args(r)
    r.add_argument("--backend", choices=("jax", "gl"), default="jax")
    r.add_argument(
        "--out", default="fur.png", help="output image: .png, .jpg/.jpeg, .tif/.tiff (fur.png)"
    )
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
        description="Render a scene through GLSL and through JAX on the GL G-buffer; print the "
        "max/mean abs error and the share of pixels over 1e-4.",
    )
    _scene_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON object")
    a = sub.add_parser(
        "animate",
        help="a wetting or drying sequence as a GIF and a contact sheet",
        description="Render the wetting (or drying) sequence of a scene to a GIF, plus a contact "
        "sheet with the difference images against the first frame (thesis Figs. 4.4, 4.7); "
        "frames are streamed into the files, and the sheet wraps into rows at most 4096 px wide.",
    )
    _scene_args(a)
    a.add_argument("--frames", type=int, default=8, help="2 to 240 frames (default: 8)")
    a.add_argument("--backend", choices=("jax", "gl"), default="gl")
    a.add_argument("--out", default="wetting.gif", help="output GIF (default: wetting.gif)")
    a.add_argument("--sheet", help="contact sheet image (default: OUT with _sheet.png)")
    v = sub.add_parser(
        "preview",
        help="the interactive window (or headless frames with --offscreen)",
        description="An interactive GLFW window: Up/Down wetness, D drying, Left/Right orbit, "
        "P next preset, S screenshot, Esc quit; fps in the title. With --offscreen --frames N: "
        "N frames headless, prints fps=<number>.",
    )
    _scene_args(v)
    v.add_argument("--offscreen", action="store_true", help="render headless (EGL) and print fps")
    v.add_argument(
        "--frames", type=int, help="render this many frames (offscreen: default 60), then stop"
    )
    v.add_argument(
        "--path",
        choices=("forward", "gbuffer"),
        default="forward",
        help="forward: one shading pass over the mesh (default); gbuffer: G-buffer + shading",
    )
    cli_fit.add_parsers(sub)
    c = sub.add_parser(
        "calibrate",
        help="dry/wet parameters from two photographs (thesis 4.1)",
        description="CIELAB medians (diffuse) and grey means (specular) of user-chosen patches of "
        "a dry and a wet photograph of the same animal -> a dry/wet parameter JSON (SPEC 5.3).",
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
    add_max_pixels(c)
    return ap


def _commands():
    from . import _render

    return {
        "render": _render.render_command,
        "parity": _render.parity_command,
        "animate": _render.animate_command,
        "preview": _render.preview_command,
        "calibrate": _render.calibrate_command,
        "fit": cli_fit.fit_command,
        "fit-batch": cli_fit.fit_batch_command,
    }


def _say(prog: str, message) -> None:
    print(f"{prog}: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the ``jaxfur`` command; returns its exit code (0 done, 1 a fit that did not
    converge, 2 bad input, 130 Ctrl-C, 143 SIGTERM).

    Signals are deferred to the command's safe points (``_interrupt``: between wetness
    levels, frames and solver steps, before the outputs are written); one during an XLA
    compile, or a second one, stops the process at once, removing what this run created.
    """
    from ._interrupt import run_cli

    return run_cli(_run, argv)


def console() -> NoReturn:
    """The ``jaxfur`` executable (and ``python -m jaxfur.cli``): ``main`` on the process's
    arguments, then the process ends with its code without the interpreter's teardown
    (``_interrupt.exit_process``)."""
    from ._interrupt import exit_process
    from ._startup import hold

    hold()  # the collector off while JAX is imported (``_startup``; ``_run`` settles it)
    exit_process(main())


def _run(argv: list[str] | None) -> int:
    try:
        args = _parser().parse_args(argv)
    except UsageError as e:
        _say(getattr(e, "prog", "jaxfur"), f"error: {e}")
        return 2
    prog = f"jaxfur {args.command}"
    from ..io._cache import caching, user_cache
    from ._startup import prebake, settle

    cache = None if getattr(args, "no_asset_cache", False) else user_cache()
    prebake(args, cache)  # the built-in textures, in a process of their own, while JAX imports
    settle()
    from ..gl._context import GLUnavailableError
    from ..io._errors import InputError
    from ..io._input import recording_inputs
    from ..io._output import on_create
    from ._interrupt import remove_on_interrupt

    try:
        with recording_inputs(), on_create(remove_on_interrupt), caching(cache):
            return _commands()[args.command](args)
    except (InputError, GLUnavailableError) as e:
        _say(prog, f"error: {e}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
