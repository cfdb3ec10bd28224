"""The JAX kernel against its GLSL twin on Mesa llvmpipe, same G-buffer, same run.

    python benchmarks/bench_gl.py [--size 1024] [--repeats 9]

GLSL: render only (G-buffer textures already uploaded; draw + glFinish), and render +
read back. JAX: ``shade`` with ``block_until_ready``; native: ``shade(...,
kernel="native")`` (the optional C kernel, model/_native.py), where built. Round-robin
medians; parity is the max / mean absolute difference of the linear float32 images
(JAX, native) and GLSL's on covered pixels.
"""

import argparse
import os
import statistics
import sys
import time

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--size", type=int, default=1024)
ap.add_argument("--repeats", type=int, default=9)
args = ap.parse_args()

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine  # noqa: E402

import jaxfur  # noqa: E402
from jaxfur.gl import (
    GLShader,  # noqa: E402
    gl_context,  # noqa: E402
)
from jaxfur.model import _native  # noqa: E402

n = args.size
ctx = gl_context()
print(
    f"# bench_gl: {n}x{n}, 2 lights, float32; {machine()}; GL: {ctx.info['GL_RENDERER']}; "
    f"median of {args.repeats}"
)
NATIVE = _native.native_available()
if NATIVE:
    print(f"# native kernel {_native.native_info()}")
print(
    "| parameters | JAX ms | native ms | GLSL render ms | GLSL render+read ms "
    "| JAX / GLSL render | native / GLSL render | max abs diff | mean abs diff "
    "| native max abs diff |"
)
print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
gb, lights = jaxfur.analytic_scene("sphere", n)
mask = np.asarray(gb.mask)
for label, params in (
    ("default (every term)", jaxfur.FurParams()),
    ("tiger, fu=0.5", jaxfur.preset("tiger").at(0.5)),
):
    gl = GLShader(gb, params, lights)
    jx = lambda: jax.block_until_ready(jaxfur.shade(gb, params, lights))  # noqa: E731

    def render_only():
        gl.render(read=False)
        gl.finish()

    nat = lambda: jax.block_until_ready(jaxfur.shade(gb, params, lights, kernel="native"))  # noqa: E731
    fns = {"jax": jx, "gl": render_only, "gl_read": gl.render}
    if NATIVE:
        fns["native"] = nat
    for fn in fns.values():
        fn()
    ts = {k: [] for k in fns}
    for _ in range(args.repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in ts.items()}
    img = gl.render()
    d = np.abs(np.asarray(jx(), np.float64) - img)[:, mask]
    dn = np.abs(np.asarray(nat(), np.float64) - img)[:, mask] if NATIVE else None
    t_nat = f"{med['native'] * 1e3:.1f}" if NATIVE else "-"
    r_nat = f"{med['native'] / med['gl']:.2f}x" if NATIVE else "-"
    print(
        f"| {label} | {med['jax'] * 1e3:.1f} | {t_nat} | {med['gl'] * 1e3:.1f} | "
        f"{med['gl_read'] * 1e3:.1f} | {med['jax'] / med['gl']:.2f}x | {r_nat} | "
        f"{d.max():.2e} | {d.mean():.2e} | {dn.max() if NATIVE else float('nan'):.2e} |",
        flush=True,
    )
    gl.release()
