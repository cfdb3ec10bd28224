"""Frame rates of the realtime GL renderer and the JAX path, and SSAA error against run time.

    python benchmarks/bench_render.py [--repeats 15] [--frames 30] [--json]

1. Render-only frame rate of the default animal on Mesa llvmpipe at 512^2 and 1024^2, as
   ``jaxfur preview --offscreen --frames N`` prints it, for both GL paths in the same run
   (``--path gbuffer``: G-buffer, shading and resolve passes; ``--path forward``, the
   default: one shading pass over the mesh and the resolve), alternating, median of 3.
2. The JAX path at 1024^2: rasterise + read back + ``shade``, against the GL frame time.
3. SSAA 1/2/4 against an 8x reference (JAX, 256^2): error and frame time, both backends
   (GL: both paths).
``--json`` also writes the numbers to ``benchmarks/results/bench_render.json``.
"""

import argparse
import dataclasses
import os
import statistics
import sys
import time

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--repeats", type=int, default=15)
ap.add_argument("--frames", type=int, default=30, help="frames per preview --offscreen run")
ap.add_argument("--json", action="store_true", help="write benchmarks/results/bench_render.json")
args = ap.parse_args()

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, preview_fps  # noqa: E402

import jaxfur  # noqa: E402
from jaxfur.gl import (  # noqa: E402
    ForwardRenderer,
    GBufferPass,
    RealtimeRenderer,
    gl_context,
)
from jaxfur.render import scene_gbuffer  # noqa: E402
from jaxfur.render._render import downsample  # noqa: E402
from jaxfur.scene import load_scene  # noqa: E402

print(
    f"# bench_render: default animal, 2 lights; {machine()}; GL: "
    f"{gl_context().info['GL_RENDERER']}; median of {args.repeats}"
)
base = load_scene(None)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this tree


def sized(w, h):
    return dataclasses.replace(base, camera=dataclasses.replace(base.camera, width=w, height=h))


def median_time(fn, n=args.repeats):
    fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def gl_frame(r, i=[0]):  # noqa: B006
    i[0] += 1
    r.set_fu((i[0] % 10) / 10)
    r.draw()
    r.ctx.finish()


results = dict(machine=machine(), preview=[], jax_path=[], ssaa=[])
print(f"\n`preview --offscreen --frames {args.frames}`, median of 3 alternating runs\n")
print("| image | G-buffer path fps | forward path fps | forward / G-buffer |")
print("|---|---:|---:|---:|")
for n in (512, 1024):
    fps = {"gbuffer": [], "forward": []}
    for _ in range(3):
        for path in fps:
            fps[path].append(preview_fps(ROOT, n, path, args.frames))
    g, f = statistics.median(fps["gbuffer"]), statistics.median(fps["forward"])
    print(f"| {n}x{n} | {g:.1f} | {f:.1f} | {f / g:.2f}x |", flush=True)
    results["preview"].append(dict(size=n, gbuffer_fps=g, forward_fps=f))

print("\n| image | GL frame ms | GL fps | JAX path ms (raster + read back + shade) | JAX / GL |")
print("|---|---:|---:|---:|---:|")
for n in (512, 1024):
    sc = sized(n, n)
    r = RealtimeRenderer(sc)
    t_gl = median_time(lambda: gl_frame(r))
    r.release()

    gp = GBufferPass(sc.mesh, sc.camera, sc.albedo, wetness=sc.wetness_map, lift=sc.lift)

    def jax_path(sc=sc, gp=gp):  # the G-buffer pass is kept, as a realtime loop would
        gp.draw()
        return jax.block_until_ready(jaxfur.shade(gp.read(), sc.fur, sc.lights, fu=0.5))

    t_jx = median_time(jax_path, n=max(5, args.repeats // 3))
    gp.release()
    print(
        f"| {n}x{n} | {t_gl * 1e3:.1f} | {1 / t_gl:.1f} | {t_jx * 1e3:.1f} | {t_jx / t_gl:.2f}x |",
        flush=True,
    )
    results["jax_path"].append(dict(size=n, gl_s=t_gl, jax_s=t_jx))

print("\n| backend | SSAA | frame ms | max abs err vs 8x | mean abs err vs 8x |")
print("|---|---:|---:|---:|---:|")
sc = sized(256, 256)
ref = downsample(np.asarray(jaxfur.shade(scene_gbuffer(sc, 8), sc.fur, sc.lights, fu=0.5)), 8)
for backend in ("gl", "gl-forward", "jax"):
    for s in (1, 2, 4):
        if backend.startswith("gl"):
            cls = ForwardRenderer if backend == "gl-forward" else RealtimeRenderer
            r = cls(dataclasses.replace(sc, fu=0.5), ssaa=s)
            r.set_fu(0.5)
            r.draw()
            img = r.read()
            t = median_time(lambda: (r.draw(), r.ctx.finish()))
            r.release()
        else:
            gb = scene_gbuffer(sc, s)
            img = downsample(np.asarray(jaxfur.shade(gb, sc.fur, sc.lights, fu=0.5)), s)
            t = median_time(
                lambda: downsample(
                    np.asarray(jaxfur.shade(scene_gbuffer(sc, s), sc.fur, sc.lights, fu=0.5)), s
                ),
                n=max(5, args.repeats // 3),
            )
        d = np.abs(img - ref)
        print(f"| {backend} | {s} | {t * 1e3:.1f} | {d.max():.2e} | {d.mean():.2e} |", flush=True)
        results["ssaa"].append(
            dict(
                backend=backend,
                ssaa=s,
                time_s=t,
                max_abs_err=float(d.max()),
                mean_abs_err=float(d.mean()),
            )
        )
if args.json:
    from _common import write_results

    write_results("bench_render", results)
