"""Value + gradient in all 15 FurParams fields: the hand-derived adjoint against JAX's AD.

    python benchmarks/bench_adjoint.py [--sizes 256,1024] [--repeats 7] [--wet] [--json]

Loss: mean squared error (linear RGB, covered pixels) between ``shade(params)`` and a
target rendered with other parameters (the images are arguments, not constants). Per size,
in one process and interleaved: the forward (loss only), ``jax.value_and_grad`` with
JAX's own reverse mode (``adjoint="jax"``, the default) and with the hand-derived adjoint
(``adjoint="hand"``, model/_adjoint.py). First call (trace + compile + run, caches cleared)
apart from the median of the later calls; ratios against the forward of the same run.
``--wet``: a ``WetDry`` (the brown dachshund) at ``fu = 0.5`` through a wetness map, the
gradient in its 30 fields and ``fu`` (what a fit of dry and wet parameters asks). The
last column: the largest difference of the two gradients, relative to the largest gradient
component (float32). ``--json`` also writes the numbers to
``benchmarks/results/bench_adjoint.json``.
"""

import argparse
import os
import sys

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--sizes", default="256,1024", help="comma-separated image sizes")
ap.add_argument("--repeats", type=int, default=7)
ap.add_argument("--wet", action="store_true", help="a WetDry and fu through a wetness map")
ap.add_argument("--json", action="store_true", help="write benchmarks/results/bench_adjoint.json")
args = ap.parse_args()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, timed_interleaved, write_results  # noqa: E402

import jaxfur  # noqa: E402

what = "WetDry + fu, wetness map" if args.wet else "FurParams, 15 fields"
print(f"# bench_adjoint: 2 lights, float32, {what}; {machine()}")
print(f"# medians of {args.repeats} runs; first call = trace + compile + one run")
print("| size | computation | first call s | run ms | vs forward | grad rel. diff |")
print("|---|---|---:|---:|---:|---:|")
results = {}
for n in (int(s) for s in args.sizes.split(",")):
    gb, lights = jaxfur.analytic_scene("sphere", n, wetness="height" if args.wet else None)
    truth = jaxfur.preset("tiger")
    if args.wet:
        target = jaxfur.shade(gb, truth, lights, fu=0.7)
        p0 = (jaxfur.preset("brown_dachshund"), jnp.asarray(0.5, jnp.float32))
    else:
        target = jaxfur.shade(gb, truth.at(0.5), lights)
        p0 = (jaxfur.FurParams(), None)
    m = gb.mask.astype(jnp.float32)

    def loss(p, gb, target, m, adjoint="jax"):
        params, fu = p
        img = jaxfur.shade(gb, params, lights, fu=fu, adjoint=adjoint)
        r = (img - target) * m
        return jnp.sum(r * r) / (3 * jnp.sum(m))

    fwd = jax.jit(loss)
    vg_jax = jax.jit(jax.value_and_grad(loss))
    vg_hand = jax.jit(jax.value_and_grad(lambda *a: loss(*a, adjoint="hand")))
    fns = {
        "forward (loss only)": lambda: fwd(p0, gb, target, m),
        "value_and_grad, JAX reverse mode": lambda: vg_jax(p0, gb, target, m),
        "value_and_grad, hand adjoint": lambda: vg_hand(p0, gb, target, m),
    }
    res = timed_interleaved(fns, repeats=args.repeats)
    base = res["forward (loss only)"][1]
    g_jax = np.array([float(x) for x in jax.tree_util.tree_leaves(res[list(fns)[1]][2][1])])
    g_hand = np.array([float(x) for x in jax.tree_util.tree_leaves(res[list(fns)[2]][2][1])])
    diff = float(np.abs(g_hand - g_jax).max() / np.abs(g_jax).max())
    results[n] = {}
    for name, (first, run, _) in res.items():
        d = f"{diff:.1e}" if "hand" in name else ""
        print(f"| {n}² | {name} | {first:.1f} | {run * 1e3:.1f} | {run / base:.2f}x | {d} |")
        results[n][name] = {"first_s": first, "run_s": run, "vs_forward": run / base}
    results[n]["grad_rel_diff"] = diff
    sys.stdout.flush()
if args.json:
    name = "bench_adjoint_wet" if args.wet else "bench_adjoint"
    print("# wrote", write_results(name, {"machine": machine(), "what": what, "sizes": results}))
