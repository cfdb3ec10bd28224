"""Value + gradient in all 15 FurParams fields: the hand-derived adjoint against JAX's AD.

    python benchmarks/bench_adjoint.py [--sizes 256,1024] [--repeats 7] [--json]

Loss: mean squared error (linear RGB, covered pixels) between ``shade(params)`` and a
target rendered with other parameters (the images are arguments, not constants). Per size,
in one process and interleaved: the forward (loss only), ``jax.value_and_grad`` with
JAX's own reverse mode (``adjoint="jax"``, the default) and with the hand-derived adjoint
(``adjoint="hand"``, model/_adjoint.py). First call (trace + compile + run, caches cleared)
apart from the median of the later calls; ratios against the forward of the same run. The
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
ap.add_argument("--json", action="store_true", help="write benchmarks/results/bench_adjoint.json")
args = ap.parse_args()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, timed_interleaved, write_results  # noqa: E402

import jaxfur  # noqa: E402

print(f"# bench_adjoint: 2 lights, float32; {machine()}")
print(f"# medians of {args.repeats} runs; first call = trace + compile + one run")
print("| size | computation | first call s | run ms | vs forward | grad rel. diff |")
print("|---|---|---:|---:|---:|---:|")
results = {}
for n in (int(s) for s in args.sizes.split(",")):
    gb, lights = jaxfur.analytic_scene("sphere", n)
    target = jaxfur.shade(gb, jaxfur.preset("tiger").at(0.5), lights)
    p0 = jaxfur.FurParams()
    m = gb.mask.astype(jnp.float32)

    def loss(p, gb, target, m, adjoint="jax"):
        r = (jaxfur.shade(gb, p, lights, adjoint=adjoint) - target) * m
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
    print("# wrote", write_results("bench_adjoint", {"machine": machine(), "sizes": results}))
