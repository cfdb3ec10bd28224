"""Value + gradient of an image loss w.r.t. all 15 FurParams fields, against the forward time.

    python benchmarks/bench_grad.py [--size 1024] [--repeats 5]

Loss: mean squared error (linear RGB, covered pixels) between ``shade(params)`` and a
target rendered with other parameters. Reports the forward pass, reverse-mode
``value_and_grad``, one forward-mode JVP in all parameters at once, and the full
forward-mode Jacobian-vector sweep (``jacfwd``, 15 JVPs), each as first call and median.
"""

import argparse
import os
import sys

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--size", type=int, default=1024)
ap.add_argument("--repeats", type=int, default=5)
args = ap.parse_args()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, timed_interleaved  # noqa: E402

import jaxfur  # noqa: E402

n = args.size
print(f"# bench_grad: {n}x{n}, 2 lights, float32; {machine()}")
gb, lights = jaxfur.analytic_scene("sphere", n)
truth = jaxfur.preset("tiger").at(0.5)
target = jaxfur.shade(gb, truth, lights)
p0 = jaxfur.FurParams()
m = gb.mask.astype(jnp.float32)


def loss(p, gb, target, m):
    # the images are arguments, not closed-over constants (which XLA would fold into the
    # program and compile for seconds)
    r = (jaxfur.shade(gb, p, lights) - target) * m
    return jnp.sum(r * r) / (3 * jnp.sum(m))


fwd = jax.jit(loss)
vg = jax.jit(jax.value_and_grad(loss))
ones = jax.tree_util.tree_map(jnp.ones_like, p0)
jvp1 = jax.jit(lambda p, *a: jax.jvp(lambda q: loss(q, *a), (p,), (ones,)))
jac = jax.jit(jax.jacfwd(loss))

fns = {
    "forward (loss only)": lambda: fwd(p0, gb, target, m),
    "value_and_grad, reverse mode, 15 fields": lambda: vg(p0, gb, target, m),
    "one JVP in all 15 fields at once": lambda: jvp1(p0, gb, target, m),
    "jacfwd, 15 JVPs": lambda: jac(p0, gb, target, m),
}
res = timed_interleaved(fns, repeats=args.repeats)
base = res["forward (loss only)"][1]
print(f"# median of {args.repeats}")
print("| computation | first call ms | run ms | vs forward |")
print("|---|---:|---:|---:|")
for name, (first, run, _) in res.items():
    print(f"| {name} | {first * 1e3:.0f} | {run * 1e3:.1f} | {run / base:.2f}x |", flush=True)
