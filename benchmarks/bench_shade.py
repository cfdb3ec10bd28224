"""Forward shading at 1024^2 with 2 lights: run time and error against a float64 run.

    python benchmarks/bench_shade.py [--size 1024] [--repeats 7] [--host-devices 2] [--json]
                                     [--native-ext PATH]

For each variant: the first call with JAX's caches cleared (trace + compile + run), the
median of later calls (``block_until_ready``, variants timed round-robin), the speed-up
over the NumPy baseline measured in the same process, and max / mean absolute error on
the covered pixels against the float64 JAX run of the same parameters.
``--host-devices N`` sets ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before
JAX starts and shards the image rows over the N host devices (``jaxfur.shard_rows``).
"JAX float32, channel-first kernel" is the kernel ``shade`` used before it evaluated the
per-pixel tree once (model/_one_pass.py): the same equations once per colour channel.
"native float32" is ``shade(..., kernel="native")`` (the optional C kernel, model/_native.py;
its threads: ``JAXFUR_NATIVE_THREADS``, else every usable CPU), called eagerly and inside a
user's ``jit`` (a ``pure_callback``, whose operands and result JAX copies).
``--native-ext PATH`` adds a row for another build of the extension (a copy of an earlier
``_native_ext*.so``), called eagerly in the same round-robin as the installed one: old and
new builds timed in one run on this shared machine.
``--json`` also writes the rows to ``benchmarks/results/bench_shade.json``.
"""

import argparse
import math
import os
import sys

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--size", type=int, default=1024)
ap.add_argument("--repeats", type=int, default=7)
ap.add_argument("--host-devices", type=int, default=1)
ap.add_argument("--json", action="store_true", help="write benchmarks/results/bench_shade.json")
ap.add_argument("--native-ext", help="another build of _native_ext (.so) to time beside it")
args = ap.parse_args()
if args.host_devices > 1:
    os.environ["XLA_FLAGS"] = (
        f"--xla_force_host_platform_device_count={args.host_devices} "
        + os.environ.get("XLA_FLAGS", "")
    )

import jax  # noqa: E402

jax.config.update(
    "jax_enable_x64", True
)  # for the float64 reference; variants pick dtypes explicitly
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, timed_interleaved  # noqa: E402
from numpy_fur import shade_numpy  # noqa: E402

import jaxfur  # noqa: E402
from jaxfur.model import _native  # noqa: E402

n = args.size
NATIVE = _native.native_available()
native = (
    f"native kernel {_native.native_info()}, {_native.threads()} threads"
    if NATIVE
    else "native kernel not built"
)
print(f"# bench_shade: {n}x{n}, 2 lights; {machine()}; {native}; median of {args.repeats}")
scene64 = jaxfur.analytic_scene("sphere", n, dtype=jnp.float64)
lights = scene64.lights
mask = np.asarray(scene64.gbuffer.mask)
to_hw3 = lambda a: np.ascontiguousarray(np.asarray(a, np.float32).transpose(1, 2, 0))  # noqa: E731
hw3 = [
    to_hw3(x)
    for x in (
        scene64.gbuffer.normal,
        scene64.gbuffer.tangent,
        scene64.gbuffer.view,
        scene64.gbuffer.albedo,
    )
]
np_lights = [(np.asarray(l.direction), np.asarray(l.color)) for l in lights]


def channel_first(params, dtype):
    """The channel-first kernel (``_radiance_impl(channels_first=True)``), masked."""
    import equinox as eqx

    from jaxfur.model._shading import _radiance_impl

    gb = scene64.gbuffer.astype(dtype)
    p = params.astype(dtype)
    f = jaxfur.Features.of(gb, p, len(lights))
    dirs = jnp.stack([jnp.asarray(l.direction, dtype) for l in lights])
    cols = jnp.stack([jnp.asarray(l.color, dtype) for l in lights])
    unmasked = eqx.tree_at(lambda g: g.mask, gb, None, is_leaf=lambda x: x is None)
    fn = jax.jit(
        lambda g, q, m: jnp.where(
            m, _radiance_impl(f, g, q, dirs, cols, jnp.zeros((), dtype), True), 0
        )
    )
    return lambda: fn(unmasked, p, gb.mask)


def variant(params, dtype, general=False, kernel="jax"):
    gb = scene64.gbuffer.astype(dtype)
    gb = jaxfur.shard_rows(gb) if args.host_devices > 1 and kernel == "jax" else gb
    p = params.astype(dtype)
    feats = jaxfur.Features.of(gb, p, len(lights)).general() if general else None
    return lambda: jaxfur.shade(gb, p, lights, features=feats, kernel=kernel)


def other_build(path):
    """The extension module built at ``path`` (a .so of ``jaxfur.model._native_ext``)."""
    import importlib.machinery
    import importlib.util

    loader = importlib.machinery.ExtensionFileLoader("_native_ext", path)
    spec = importlib.util.spec_from_file_location("_native_ext", path, loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


OTHER = other_build(args.native_ext) if NATIVE and args.native_ext else None


def with_build(mod, fn):
    """``fn`` run with ``kernel="native"`` calling the module ``mod``."""

    def call():
        saved, _native._ext = _native._ext, mod
        try:
            return fn()
        finally:
            _native._ext = saved

    return call


def native_in_jit(params):
    """The native kernel inside a user's jit (a pure_callback: its operands are copied)."""
    gb = scene64.gbuffer.astype(jnp.float32)
    fn = jax.jit(lambda g, q: jaxfur.shade(g, q, lights, kernel="native"))
    p = params.astype(jnp.float32)
    return lambda: fn(gb, p)


SETS = {
    "default (every term)": jaxfur.FurParams(),
    "lean: dalmatian rho, ni=inf, rho_surface=0": jaxfur.preset("dalmatian").dry.replace(
        ni=math.inf, rho_surface=0.0
    ),
}
rows = []
print("| parameters | variant | first call ms | run ms | vs NumPy | max abs err | mean abs err |")
print("|---|---|---:|---:|---:|---:|---:|")
for label, params in SETS.items():
    pd = {k: float(getattr(params, k)) for k in jaxfur.FIELDS}
    fns = {
        "NumPy float32 (baseline)": lambda pd=pd: shade_numpy(*hw3, pd, np_lights).transpose(
            2, 0, 1
        ),
        "JAX float32, general path": variant(params, jnp.float32, general=True),
        "JAX float32, specialised": variant(params, jnp.float32),
        "JAX float32, channel-first kernel": channel_first(params, jnp.float32),
        **(
            {
                "native float32 (kernel='native')": variant(params, jnp.float32, kernel="native"),
                "native float32 inside jit (callback)": native_in_jit(params),
            }
            if NATIVE
            else {}
        ),
        **(
            {
                f"native float32, build {args.native_ext}": with_build(
                    OTHER, variant(params, jnp.float32, kernel="native")
                )
            }
            if OTHER is not None
            else {}
        ),
        "JAX float64": variant(params, jnp.float64),
        "JAX bfloat16": variant(params, jnp.bfloat16),
        "JAX float16": variant(params, jnp.float16),
    }
    res = timed_interleaved(fns, repeats=args.repeats)
    ref = np.asarray(res["JAX float64"][2])
    t_np = res["NumPy float32 (baseline)"][1]
    t_cf = res["JAX float32, channel-first kernel"][1]
    for name, (first, run, out) in res.items():
        d = np.abs(np.asarray(out, np.float64) - ref)[:, mask]
        first_ms = "-" if name.startswith("NumPy") else f"{first * 1e3:.0f}"
        print(
            f"| {label} | {name} | {first_ms} | {run * 1e3:.1f} | {t_np / run:.1f}x | "
            f"{d.max():.2e} | {d.mean():.2e} |",
            flush=True,
        )
        rows.append(
            dict(
                parameters=label, variant=name, first_s=first, run_s=run, vs_numpy=t_np / run,
                max_abs_err=float(d.max()), mean_abs_err=float(d.mean()),
            )
        )  # fmt: skip
    print(
        f"\n{label}: specialised / channel-first kernel = "
        f"{res['JAX float32, specialised'][1] / t_cf:.2f}x (same run)",
        flush=True,
    )
    if NATIVE:
        t_nat = res["native float32 (kernel='native')"][1]
        print(
            f"{label}: native / JAX float32 specialised = "
            f"{t_nat / res['JAX float32, specialised'][1]:.2f}x, native vs NumPy "
            f"{t_np / t_nat:.1f}x (same run)",
            flush=True,
        )
    if OTHER is not None:
        t_other = res[f"native float32, build {args.native_ext}"][1]
        print(
            f"{label}: native / build {args.native_ext} = {t_nat / t_other:.3f}x; that build "
            f"vs NumPy {t_np / t_other:.1f}x (same run)",
            flush=True,
        )
    print()
if args.json:
    from _common import write_results

    write_results("bench_shade", dict(size=n, machine=machine(), rows=rows))
