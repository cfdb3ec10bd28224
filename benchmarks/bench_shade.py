"""Forward shading at 1024^2 with 2 lights: run time and error against a float64 run.

    python benchmarks/bench_shade.py [--size 1024] [--repeats 7] [--host-devices 2]

Reports, for each variant, the first call (trace + compile) and the median of later calls
(``block_until_ready``), and max / mean absolute error on covered pixels against the
float64 JAX run; ratios are against the NumPy baseline measured in the same process.
``--host-devices N`` sets ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before
JAX starts and shards the image rows over the N host devices (``jaxfur.shard_rows``).
"""

import argparse
import math
import os
import sys

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--size", type=int, default=1024)
ap.add_argument("--repeats", type=int, default=7)
ap.add_argument("--host-devices", type=int, default=1)
args = ap.parse_args()
if args.host_devices > 1:
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={args.host_devices} " + os.environ.get("XLA_FLAGS", "")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # for the float64 reference; variants pick dtypes explicitly
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import jaxfur  # noqa: E402
from _common import machine, timed, timed_plain  # noqa: E402
from numpy_fur import shade_numpy  # noqa: E402

n = args.size
print(f"# bench_shade: {n}x{n}, 2 lights; {machine()}")
scene64 = jaxfur.analytic_scene("sphere", n, dtype=jnp.float64)
lights = scene64.lights
mask = np.asarray(scene64.gbuffer.mask)


def prepare(gb):
    return jaxfur.shard_rows(gb) if args.host_devices > 1 else gb


def err(img, ref):
    d = np.abs(np.asarray(img, np.float64) - ref)[:, mask]
    return d.max(), d.mean()


rows = []


def report(name, first, run, e, base):
    rows.append((name, first, run, e, base))
    mx, mean = e
    ratio = "" if base is None else f"{base / run:6.1f}x"
    print(f"| {name:42s} | {first * 1e3:9.0f} | {run * 1e3:8.1f} | {ratio:>8s} | {mx:9.2e} | {mean:9.2e} |", flush=True)


def jax_variant(params, dtype, features=None, gb64=scene64.gbuffer):
    gb = prepare(gb64.astype(dtype))
    p = params.astype(dtype)
    feats = features(gb, p) if features else None
    return timed(lambda: jaxfur.shade(gb, p, lights, features=feats), repeats=args.repeats)


print("| variant | first call ms | run ms | vs NumPy | max abs err | mean abs err |")
print("|---|---:|---:|---:|---:|---:|")
for label, params in (("default (all terms)", jaxfur.FurParams()),
                      ("lean (dalmatian, ni=inf, rho_surface=0)", jaxfur.preset("dalmatian").dry.replace(ni=math.inf, rho_surface=0.0))):  # fmt: skip
    _, t64, ref = jax_variant(params, jnp.float64)
    ref = np.asarray(ref)
    gb = scene64.gbuffer
    to_hw3 = lambda a: np.ascontiguousarray(np.asarray(a, np.float32).transpose(1, 2, 0))  # noqa: E731
    N, T, E, A = map(to_hw3, (gb.normal, gb.tangent, gb.view, gb.albedo))
    pd = {k: float(getattr(params, k)) for k in jaxfur.FIELDS}
    ls = [(np.asarray(l.direction), np.asarray(l.color)) for l in lights]
    t_np, out_np = timed_plain(shade_numpy, N, T, E, A, pd, ls, repeats=max(3, args.repeats // 2))
    out_np = np.where(mask[..., None], out_np, 0).transpose(2, 0, 1)
    report(f"{label}: NumPy float32 (baseline)", t_np, t_np, err(out_np, ref), t_np)
    f1, t1, o1 = jax_variant(params, jnp.float32, lambda g, p: jaxfur.Features.of(g, p, 2).general())
    report(f"{label}: JAX float32 general path", f1, t1, err(o1, ref), t_np)
    f2, t2, o2 = jax_variant(params, jnp.float32)
    report(f"{label}: JAX float32 specialised", f2, t2, err(o2, ref), t_np)
    report(f"{label}: JAX float64", math.nan, t64, (0.0, 0.0), t_np)
    for dt in (jnp.bfloat16, jnp.float16):
        f3, t3, o3 = jax_variant(params, dt)
        report(f"{label}: JAX {jnp.dtype(dt).name}", f3, t3, err(o3, ref), t_np)
