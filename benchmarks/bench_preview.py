"""``jaxfur preview --offscreen`` of the default dog: fps of this tree against a baseline.

    python benchmarks/bench_preview.py [--sizes 512 1024] [--frames 60] [--repeats 3]
        [--paths forward gbuffer] [--baseline DIR]

Each measurement is its own process running ``jaxfur preview --offscreen --frames N
--path P`` on the built-in dog at n x n (what the CLI prints, first frame not counted).
With ``--baseline DIR`` (a checkout of another commit, e.g. ``git archive HEAD jaxfur
shaders | tar -x -C DIR``) each measurement of this tree is followed by the same one of
DIR's, so both see the same machine load; the table gives medians and the ratio.

``--floor``: in this process, the forward renderer of this tree drawing the same mesh with
``benchmarks/floor.frag`` (a constant colour) against the fur shader, frames interleaved,
both as preview draws (``cull=True``): what rasterisation, clears and the frame's fixed
work cost without the shading.
"""

import argparse
import os
import statistics
import sys

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
ap.add_argument("--frames", type=int, default=60)
ap.add_argument("--repeats", type=int, default=3)
ap.add_argument("--paths", nargs="+", default=["forward", "gbuffer"])
ap.add_argument("--baseline", help="another tree's root (holding jaxfur/), run interleaved")
ap.add_argument("--floor", action="store_true", help="the constant-colour floor instead")
args = ap.parse_args()

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def floor_table() -> None:
    """Frame times of the fur shader and of floor.frag on the same renderer setup."""
    import dataclasses
    import time
    from unittest import mock

    from jaxfur.gl import _forward
    from jaxfur.scene import load_scene

    with open(os.path.join(HERE, "benchmarks", "floor.frag")) as f:
        floor = f.read()
    real = _forward.forward_sources

    def floor_sources(features, flags):
        vert, frag = real(features, flags)
        return vert, frag.split("\n", 1)[0] + "\n" + floor  # the same #version line

    print(f"\n# the floor: forward renderer, {args.frames} frames each, median of {args.repeats}")
    print("| image | fur shader fps | constant colour fps | fur shader ms | floor ms |")
    print("|---|---:|---:|---:|---:|")
    for n in args.sizes:
        sc = load_scene(None)
        sc.camera = dataclasses.replace(sc.camera, width=n, height=n)
        fur = _forward.ForwardRenderer(sc, cull=True)  # as preview draws it
        with mock.patch.object(_forward, "forward_sources", floor_sources):
            flat = _forward.ForwardRenderer(sc, cull=True)
        times = {"fur": [], "floor": []}
        for r in (fur, flat):
            r.draw()
        for _ in range(args.repeats):
            for k, r in (("fur", fur), ("floor", flat)):
                r.ctx.finish()
                t0 = time.perf_counter()
                for _ in range(args.frames):
                    r.draw()
                r.ctx.finish()
                times[k].append((time.perf_counter() - t0) / args.frames)
        a, b = statistics.median(times["fur"]), statistics.median(times["floor"])
        print(f"| {n}x{n} | {1 / a:.1f} | {1 / b:.1f} | {a * 1e3:.1f} | {b * 1e3:.1f} |")
        fur.release()
        flat.release()


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, preview_fps  # noqa: E402

print(f"# bench_preview: {machine()}")
if args.floor:
    sys.path.insert(0, HERE)
    floor_table()
    sys.exit(0)
trees = {"this": HERE} | ({"baseline": os.path.abspath(args.baseline)} if args.baseline else {})
print(f"# preview --offscreen --frames {args.frames}, default dog; median of {args.repeats}")
head = "| image | path | " + " | ".join(f"{k} fps" for k in trees)
print(head + (" | this / baseline |" if args.baseline else " |"))
print("|---|---|" + "---:|" * (len(trees) + bool(args.baseline)))
for n in args.sizes:
    for path in args.paths:
        runs = {k: [] for k in trees}
        for _ in range(args.repeats):
            for k, root in trees.items():
                runs[k].append(preview_fps(root, n, path, args.frames))
        med = {k: statistics.median(v) for k, v in runs.items()}
        row = f"| {n}x{n} | {path} | " + " | ".join(f"{med[k]:.1f}" for k in trees)
        if args.baseline:
            row += f" | {med['this'] / med['baseline']:.2f}x"
        print(
            row + " |",
            "  runs:",
            {k: [round(x, 1) for x in v] for k, v in runs.items()},
            flush=True,
        )
