"""``jaxfur render | parity | animate | preview | calibrate``.

Each command checks in this order, so that nothing is computed or written for bad input:
options, output paths (``io.output_file``), inputs (through ``jaxfur.io``, logged), outputs
against inputs (``io.check_outputs``), the budget (GL size, memory), then works and writes
atomically.
"""

from __future__ import annotations

import os
import time

from ..io._budget import check_memory, check_samples, max_pixels_override, render_bytes
from ..io._errors import InputError
from ..io._input import current_inputs
from ..io._output import (
    GIF_FORMATS,
    IMAGE_FORMATS,
    JSON_FORMATS,
    NPY_FORMATS,
    check_outputs,
    output_file,
)
from ._interrupt import check_interrupt, writing_outputs
from ._util import (
    UsageError,
    check_fu,
    check_preset,
    check_size,
    gl_max_texture,
    jax_compile_cache,
    progress_bar,
)

SHEET_MAX_WIDTH = 4096  # the contact sheet wraps into rows at most this wide
_LOWER = "--width/--height (or the scene's camera) or --ssaa"


def load_cli_scene(args, *, max_texture: int, width=None, height=None, ssaa: int = 1):
    """The scene of ``--scene`` with ``--params``/``--preset``/``--fu`` applied; textures
    limited for a render of ``ssaa`` (``--max-pixels`` raises the limit). ``--preset``
    swaps the fur parameters and, on the built-in mesh without an ``albedo`` in the scene
    file, the breed texture too (``load_scene(preset=...)``); ``--params`` swaps the fur
    parameters and the colour factors (a fit's params.json: its albedo, skin and light
    factors replace those of the scene's own ``[fur] params``, ``load_scene(fur=...)``)."""
    from ..scene._file import load_scene
    from ..scene._params_file import load_fit_params

    check_fu(args.fu)
    check_preset(args.preset)
    if args.params is not None and args.preset is not None:
        raise UsageError("--params and --preset both override the fur; choose one")
    fur = load_fit_params(args.params, "--params") if args.params is not None else None  # cheap
    scene = load_scene(
        args.scene,
        width=width,
        height=height,
        ssaa=ssaa,
        max_pixels=max_pixels_override(args.max_pixels),
        max_side=max_texture,
        preset=args.preset,
        fur=fur,
    )
    if args.fu is not None:
        scene.fu = args.fu
    return scene


def check_covered(gb, scene, what: str = "render") -> None:
    """An ``InputError`` when the camera sees no part of the mesh (an all-black image)."""
    import numpy as np

    if not np.asarray(gb.mask).any():
        raise InputError(
            f"{scene.name}: the camera sees no part of the mesh; nothing to {what} (give a "
            "[camera] eye and target that look at it, or leave them out to fit the camera "
            "to a mesh file)"
        )


def _budget(width, height, ssaa, max_texture, *, out_pixels=0, held=0, factor=1, what="render"):
    if max_texture is not None:
        check_samples(width, height, ssaa, max_texture, _LOWER)
    need = render_bytes(factor * width * height * ssaa * ssaa, out_pixels, held)
    check_memory(need, f"{what} {width}x{height} at --ssaa {ssaa}", _LOWER)


def render_command(args) -> int:
    import jax

    from ..model._presets import PRESETS

    if args.list_presets:
        print("\n".join(PRESETS))
        return 0
    if args.float64 and args.backend == "gl":
        raise UsageError("--float64 applies to the JAX backend")
    check_size(args.width, "--width")
    check_size(args.height, "--height")
    if args.strip is not None and not (2 <= args.strip <= 16):
        raise UsageError(f"--strip {args.strip}: expected 2 to 16 wetness levels")
    out = output_file(args.out, "--out", IMAGE_FORMATS)
    lin = output_file(args.linear, "--linear", NPY_FORMATS) if args.linear is not None else None
    if args.float64:
        jax.config.update("jax_enable_x64", True)  # entry point, not library code
    jax_compile_cache(args)  # the next render of this kind loads its programs
    import numpy as np

    from ..scene._images import save_npy, save_png

    n = args.strip or 1
    if args.analytic:
        render_one, w, h = _analytic(args, n, [out, lin])
    else:
        render_one, w, h = _mesh(args, n, [out, lin])
    t0 = time.perf_counter()
    base = args.fu
    levels = [base] if args.strip is None else list(np.linspace(0.0, 1.0, args.strip))
    images = []
    for i, fu in enumerate(levels):
        images.append(render_one(None if fu is None else float(fu)))
        check_interrupt()  # a safe point: between wetness levels
        progress_bar(i + 1, len(levels), "rendering", t0)
    img = np.concatenate(images, axis=2)
    if not np.isfinite(img).all():
        raise RuntimeError(
            "shading produced non-finite values (please report this with the command line)"
        )
    with writing_outputs():  # both files or neither
        save_png(out, img)
        if lin is not None:
            save_npy(lin, img)
    print(
        f"wrote {args.out} ({w * n}x{h}, {n} wetness level(s), {args.backend}, "
        f"{time.perf_counter() - t0:.2f} s)"
    )
    return 0


def _analytic(args, n, outputs):
    import jax.numpy as jnp

    from ..model._presets import PRESET_ALBEDO, preset
    from ..render._render import downsample, shade_with
    from ..scene._analytic import analytic_scene
    from ..scene._factors import factor_gbuffer
    from ..scene._params_file import load_fit_params

    check_fu(args.fu)
    check_preset(args.preset)
    if args.scene is not None:
        raise UsageError("--analytic renders its own scene; leave out --scene")
    if args.params is not None and args.preset is not None:
        raise UsageError("--params and --preset both give the fur; choose one")
    params, factors = (
        load_fit_params(args.params, "--params")
        if args.params is not None
        else (preset(args.preset or "brown_dachshund"), None)
    )
    w = args.width or 512
    h = args.height or w
    check_outputs(outputs, current_inputs())
    _budget(
        w,
        h,
        args.ssaa,
        gl_max_texture() if args.backend == "gl" else None,
        out_pixels=2 * n * w * h,
    )
    scene = analytic_scene(
        args.analytic,
        w * args.ssaa,
        h * args.ssaa,
        albedo=PRESET_ALBEDO.get(
            args.preset or "brown_dachshund", PRESET_ALBEDO["brown_dachshund"]
        ),
        wetness=args.wetness_map,
        tangent_map=args.tangent_map,
        dtype=jnp.float64 if args.float64 else jnp.float32,
    )
    try:  # a fit's colour factors (--params): on the albedo, skin and light colours
        gb, lights = factor_gbuffer(scene.gbuffer, scene.lights, factors)
    except ValueError as e:  # factors.lights of another length than the scene's lights
        raise InputError(f"--analytic {args.analytic}: {e}") from None

    def one(fu):
        fu = 0.0 if fu is None else fu
        return downsample(shade_with(args.backend, gb, params, lights, fu, args.drying), args.ssaa)

    return one, w, h


def _mesh(args, n, outputs):
    from ..render._render import downsample, scene_gbuffer, shade_gbuffer

    max_texture = gl_max_texture()  # the G-buffer pass runs on GL for either backend
    scene = load_cli_scene(
        args, max_texture=max_texture, width=args.width, height=args.height, ssaa=args.ssaa
    )
    w, h = scene.camera.width, scene.camera.height
    check_outputs(outputs, current_inputs())
    _budget(w, h, args.ssaa, max_texture, out_pixels=2 * n * w * h)
    gb = scene_gbuffer(scene, args.ssaa)
    check_covered(gb, scene)
    if args.float64:
        import jax.numpy as jnp

        gb = gb.astype(jnp.float64)

    def one(fu):
        fu = scene.fu if fu is None else fu
        return downsample(shade_gbuffer(gb, scene, args.backend, fu, args.drying), args.ssaa)

    return one, w, h


def parity_command(args) -> int:
    import json

    from ..render._render import parity

    jax_compile_cache(args)
    max_texture = gl_max_texture()
    scene = load_cli_scene(args, max_texture=max_texture, ssaa=args.ssaa)
    cam = scene.camera
    _budget(cam.width, cam.height, args.ssaa, max_texture, factor=2, what="parity")
    try:
        res = parity(scene, fu=scene.fu, drying=args.drying, ssaa=args.ssaa)
    except ValueError as e:  # the camera sees no part of the mesh
        raise InputError(str(e)) from None
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"max abs error {res['max_abs_error']:.3e}, "
            f"mean abs error {res['mean_abs_error']:.3e}, "
            f"pixels over 1e-4: {100 * res['frac_over_1e-4']:.3f} %"
        )
    return 0


def sheet_grid(n: int, width: int) -> tuple[int, int]:
    """``(columns, rows)`` of a contact sheet of ``n`` frames ``width`` wide: as many
    columns as fit in ``SHEET_MAX_WIDTH`` (at least one)."""
    cols = max(1, min(n, SHEET_MAX_WIDTH // width))
    return cols, -(-n // cols)


def animate_command(args) -> int:
    import numpy as np
    from PIL import Image

    from ..io._output import write_gif, write_image
    from ..model._colour import to_uint8
    from ..render._render import downsample, scene_gbuffer, shade_gbuffer

    if not (2 <= args.frames <= 240):
        raise UsageError(f"--frames {args.frames}: expected 2 to 240")
    out = output_file(args.out, "--out", GIF_FORMATS)
    jax_compile_cache(args)
    sheet_path = (
        args.sheet if args.sheet is not None else os.path.splitext(args.out)[0] + "_sheet.png"
    )
    sheet = output_file(sheet_path, "--sheet", IMAGE_FORMATS)
    max_texture = gl_max_texture()
    scene = load_cli_scene(args, max_texture=max_texture, ssaa=args.ssaa)
    w, h, n = scene.camera.width, scene.camera.height, args.frames
    check_outputs([out, sheet], current_inputs())
    cols, rows = sheet_grid(n, w)
    held = n * w * h + 3 * (cols * w) * (rows * 2 * h)  # GIF palette frames, the sheet
    _budget(w, h, args.ssaa, max_texture, out_pixels=3 * w * h, held=held, what="animate")
    gb = scene_gbuffer(scene, args.ssaa)
    check_covered(gb, scene, "animate")
    levels = np.linspace(0.0, 1.0, n)
    if args.drying:
        levels = levels[::-1]  # from soaked to dry
    grid = np.zeros((rows * 2 * h, cols * w, 3), np.uint8)
    pics, first = [], None
    t0 = time.perf_counter()
    for i, fu in enumerate(levels):
        # one frame at a time, kept as the GIF's palette image (1 byte a pixel) and in the
        # sheet: frames on top, |frame - first| x 4 below (the thesis' difference images)
        f = downsample(shade_gbuffer(gb, scene, args.backend, float(fu), args.drying), args.ssaa)
        check_interrupt()  # a safe point: between frames
        first = f if first is None else first
        r, c = divmod(i, cols)
        y, x = r * 2 * h, c * w
        frame = to_uint8(f)
        grid[y : y + h, x : x + w] = frame
        grid[y + h : y + 2 * h, x : x + w] = to_uint8(np.clip(4 * np.abs(f - first), 0, 1))
        pics.append(Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE))
        progress_bar(i + 1, n, "animating", t0)
    with writing_outputs():  # the GIF and the sheet, or neither
        write_gif(out, pics)
        write_image(sheet, grid)
    print(f"wrote {args.out} ({n} frames) and {sheet_path} ({rows} row(s) of {cols} frames)")
    return 0


def preview_command(args) -> int:
    from ..gl._context import close_window, window_context
    from ._preview import offscreen_fps, run_window

    if args.frames is not None and not (1 <= args.frames <= 100_000):
        raise UsageError(f"--frames {args.frames}: expected 1 to 100000")
    jax_compile_cache(args)
    if args.offscreen:
        window, max_texture = None, gl_max_texture()
    else:  # the window's context first: no EGL context may be current before it (gl/_context)
        window = window_context(1, 1, "jaxfur", visible=False)
        max_texture = gl_max_texture(window[2])
    try:
        scene = load_cli_scene(args, max_texture=max_texture, ssaa=args.ssaa)
        cam = scene.camera
        _budget(cam.width, cam.height, args.ssaa, max_texture, what="preview")
        if window is None:
            fps = offscreen_fps(
                scene, args.frames or 60, ssaa=args.ssaa, drying=args.drying, path=args.path
            )
        else:
            fps = run_window(
                scene,
                ssaa=args.ssaa,
                drying=args.drying,
                max_frames=args.frames,
                path=args.path,
                window=window,
            )
    finally:
        if window is not None:
            close_window(window)
    print(f"fps={fps:.1f}")
    return 0


def _boxes(specs, flag, sizes):
    out = []
    for spec in specs or []:
        try:
            x0, y0, x1, y1 = (int(v) for v in spec.split(","))
        except ValueError:
            raise UsageError(f"{flag} {spec!r}: expected four integers X0,Y0,X1,Y1") from None
        for name, (w, h) in sizes.items():
            if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
                raise UsageError(
                    f"{flag} {spec}: empty or outside the {w}x{h} photograph {name} "
                    f"(0 <= X0 < X1 <= {w}, 0 <= Y0 < Y1 <= {h})"
                )
        out.append((x0, y0, x1, y1))
    return out


def calibrate_command(args) -> int:
    from ..fitting._calibrate import calibrate
    from ..io._budget import photo_limit
    from ..io._input import image_size
    from ..io._output import write_json
    from ..model._presets import PRESETS, preset
    from ..scene._images import load_image

    out = output_file(args.out, "--out", JSON_FORMATS)
    if args.base not in PRESETS:
        raise UsageError(
            f"--base {args.base!r}: unknown preset; known presets: {', '.join(PRESETS)}"
        )
    limit = photo_limit(max_pixels_override(args.max_pixels))
    sizes = {
        f"{flag} {path}": image_size(path, flag)
        for flag, path in (("--dry", args.dry), ("--wet", args.wet))
    }
    boxes = _boxes(args.box, "--box", sizes)
    spec_boxes = _boxes(args.spec_box, "--spec-box", sizes) or None
    check_outputs([out], current_inputs())
    dry = load_image(args.dry, colour=False, where="--dry", limit=limit)
    wet = load_image(args.wet, colour=False, where="--wet", limit=limit)
    try:
        c = calibrate(dry, wet, boxes, spec_boxes, base=preset(args.base))
    except ValueError as e:  # black patches, a negative coefficient: the photographs' fault
        raise InputError(f"--dry {args.dry}, --wet {args.wet}: {e}") from None
    with writing_outputs():
        write_json(out, c.params.to_dict())
    print(
        f"diffuse: median L* {c.L_dry_median:.2f} -> {c.L_wet_median:.2f} "
        f"({-100 * c.delta_diffuse:+.1f} %), Kd_wet = {float(c.params.wet.Kd):.3f}"
    )
    print(
        f"specular: mean grey L* {c.L_dry_grey_mean:.2f} -> {c.L_wet_grey_mean:.2f} "
        f"({100 * c.delta_specular:+.1f} %), Ks_wet = {float(c.params.wet.Ks):.3f}"
    )
    print(f"wrote {args.out}")
    return 0
