"""Command line: ``jaxfur render ...``.

JAX is imported only after the arguments are parsed, so ``--help`` is instant and
``XLA_FLAGS`` (which must be set before JAX initialises) can still be chosen here.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jaxfur", description="Dry and Wet Fake Fur shading in JAX.")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "render",
        help="render a scene to a PNG (default: the analytic fur sphere)",
        description="Render the analytic default scene (a furry sphere, two lights) to an sRGB PNG.",
    )
    r.add_argument("--out", default="fur.png", help="output PNG path (default: fur.png)")
    r.add_argument("--linear", metavar="NPY", help="also write the linear float32 (3, h, w) image as .npy")
    r.add_argument("--preset", default="brown_dachshund", help="fur preset name (see --list-presets)")
    r.add_argument("--params", metavar="JSON", help="dry/wet parameter JSON (as written by WetDry.save); overrides --preset")
    r.add_argument("--fu", type=float, default=0.0, help="global wetness in [0, 1] (default 0 = dry)")
    r.add_argument("--strip", type=int, metavar="N", help="render N wetness levels from dry to wet side by side")
    r.add_argument("--shape", choices=("sphere", "patch"), default="sphere")
    r.add_argument("--width", type=int, default=512)
    r.add_argument("--height", type=int, help="default: the width")
    r.add_argument("--wetness-map", choices=("height",), help="per-pixel wetness: 'height' wets the top first")
    r.add_argument("--drying", action="store_true", help="drive the drying map (inverted wetness map)")
    r.add_argument("--tangent-map", action="store_true", help="use a synthetic dynamic tangent map")
    r.add_argument("--float64", action="store_true", help="shade in float64 (reference precision)")
    r.add_argument("--list-presets", action="store_true", help="print the preset names and exit")
    return ap


def _render(args) -> int:
    import jax
    import numpy as np

    if args.float64:
        jax.config.update("jax_enable_x64", True)  # entry point, not library code
    import jax.numpy as jnp

    from . import PRESET_ALBEDO, PRESETS, WetDry, analytic_scene, preset, save_npy, save_png, shade

    if args.list_presets:
        print("\n".join(PRESETS))
        return 0
    if args.width < 1 or (args.height is not None and args.height < 1):
        raise UsageError(f"--width/--height must be positive, got {args.width}x{args.height}")
    if args.width * (args.height or args.width) > 8192 * 8192:
        raise UsageError("image larger than 8192x8192; use a smaller --width/--height")
    if not (0.0 <= args.fu <= 1.0):
        raise UsageError(f"--fu {args.fu} is outside [0, 1] (0 = dry, 1 = fully wet)")
    if args.strip is not None and not (2 <= args.strip <= 16):
        raise UsageError(f"--strip {args.strip}: expected 2 to 16 wetness levels")
    for path, flag in ((args.out, "--out"), (args.linear, "--linear")):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            raise UsageError(f"{flag} {path}: directory does not exist")
    try:
        params = WetDry.load(args.params) if args.params else preset(args.preset)
    except ValueError as e:
        raise UsageError(str(e)) from None
    albedo = PRESET_ALBEDO.get(args.preset, PRESET_ALBEDO["brown_dachshund"])
    dtype = jnp.float64 if args.float64 else jnp.float32
    scene = analytic_scene(
        args.shape, args.width, args.height, albedo=albedo, wetness=args.wetness_map,
        tangent_map=args.tangent_map, dtype=dtype,
    )  # fmt: skip
    levels = [args.fu] if args.strip is None else list(np.linspace(0.0, 1.0, args.strip))
    t0 = time.perf_counter()
    images = []
    for i, fu in enumerate(levels):
        img = shade(scene.gbuffer, params, scene.lights, fu=float(fu), drying=args.drying)
        images.append(img.block_until_ready())
        if len(levels) > 1:
            print(f"\rrendering fu={fu:.2f} [{i + 1}/{len(levels)}]", end="", file=sys.stderr, flush=True)
    if len(levels) > 1:
        print(file=sys.stderr)
    out = jnp.concatenate(images, axis=2)
    elapsed = time.perf_counter() - t0
    if not bool(jnp.isfinite(out).all()):
        raise RuntimeError("shading produced non-finite values (please report this with the command line)")
    save_png(args.out, out)
    if args.linear:
        save_npy(args.linear, out)
    h, w = out.shape[1:]
    print(f"wrote {args.out} ({w}x{h}, {len(levels)} wetness level(s), {elapsed:.2f} s incl. compile)")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "render":
            return _render(args)
    except UsageError as e:
        print(f"jaxfur {args.command}: error: {e}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
