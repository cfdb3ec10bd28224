"""Solvers and image sizes: loss and parameter error against wall time for one fit.

    python benchmarks/bench_fit.py [--sizes 64,128,256] [--max-steps 200]

Targets: the built-in dog rendered with the tiger preset at fu = 0 and 1; start:
WetDry.default() perturbed (Kd, Ks, p); free: Kd, Ks, p (dry and wet). Each solver
reports compile and run time separately, the final loss, and the worst relative parameter
error. Gradient descent and Adam (a plain loop in jaxfur.fit: optimistix has Adam only
through optax) are the first-order baselines; Adam gets 5x the step budget.
"""

import argparse
import dataclasses
import os
import sys

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--sizes", default="64,128,256")
ap.add_argument("--max-steps", type=int, default=200)
args = ap.parse_args()

import jax.numpy as jnp  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import jaxfur  # noqa: E402
from _common import machine  # noqa: E402
from jaxfur.fit import fit, unknowns  # noqa: E402
from jaxfur.render import scene_gbuffer  # noqa: E402
from jaxfur.scene import load_scene  # noqa: E402

print(f"# bench_fit: tiger from a perturbed default, free Kd,Ks,p; {machine()}")
print("| image | solver | steps | compile s | run s | final loss | worst rel. param error |")
print("|---|---|---:|---:|---:|---:|---:|")
truth = jaxfur.preset("tiger")
base = jaxfur.WetDry.default()
start = jaxfur.WetDry(base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0))
free = ("Kd", "Ks", "p")
for n in (int(s) for s in args.sizes.split(",")):
    sc = load_scene(None)
    sc.camera = dataclasses.replace(sc.camera, width=n, height=n)
    gb = scene_gbuffer(sc)
    targets = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=f) for f in (0.0, 1.0)])
    for solver in ("lm", "gn", "bfgs", "gd", "adam"):
        steps = args.max_steps * (5 if solver == "adam" else 1)
        res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free, solver=solver, max_steps=steps)
        worst = 0.0
        for k in unknowns(free):
            side = "wet" if k.startswith("wet.") else "dry"
            a, b = float(getattr(getattr(res.params, side), k[4:])), float(getattr(getattr(truth, side), k[4:]))
            worst = max(worst, abs(a - b) / abs(b))
        print(f"| {n}x{n} | {solver} | {res.steps} | {res.compile_s:.2f} | {res.run_s:.3f} | {res.loss:.2e} | {worst:.1e} |", flush=True)
