"""Frame rates of the realtime GL renderer and the JAX path, and SSAA error against run time.

    python benchmarks/bench_render.py [--repeats 15]

1. Render-only frame rate of the default animal (G-buffer, shading and resolve passes on
   Mesa llvmpipe; what ``preview --offscreen`` measures) at 512^2 and 1024^2.
2. The JAX path at 1024^2: rasterise + read back + ``shade``, against the GL frame time.
3. SSAA 1/2/4 against an 8x reference (JAX, 256^2): error and frame time, both backends.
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
args = ap.parse_args()

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine  # noqa: E402

import jaxfur  # noqa: E402
from jaxfur.gl import (
    GBufferPass,  # noqa: E402
    RealtimeRenderer,  # noqa: E402
    gl_context,  # noqa: E402
)
from jaxfur.render import scene_gbuffer  # noqa: E402
from jaxfur.render._render import downsample  # noqa: E402
from jaxfur.scene import load_scene  # noqa: E402

print(
    f"# bench_render: default animal, 2 lights; {machine()}; GL: "
    f"{gl_context().info['GL_RENDERER']}; median of {args.repeats}"
)
base = load_scene(None)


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

print("\n| backend | SSAA | frame ms | max abs err vs 8x | mean abs err vs 8x |")
print("|---|---:|---:|---:|---:|")
sc = sized(256, 256)
ref = downsample(np.asarray(jaxfur.shade(scene_gbuffer(sc, 8), sc.fur, sc.lights, fu=0.5)), 8)
for backend in ("gl", "jax"):
    for s in (1, 2, 4):
        if backend == "gl":
            r = RealtimeRenderer(dataclasses.replace(sc, fu=0.5), ssaa=s)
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
