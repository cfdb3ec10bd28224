"""Fitting: recovery, noise against the standard errors, and solvers x image sizes.

    python benchmarks/bench_fit.py [--parts recovery,noise,solvers] [--sizes 64,128,256,512]
                                   [--solvers lm,lm-qr,gn,bfgs,gd,adam] [--max-steps 200]
                                   [--seeds 5] [--step-size 1024]

All targets are the built-in dog rendered with the tiger preset (thesis Table 4.3), dry
(fu = 0) and soaked (fu = 1), float32.

- recovery: 256², the default free set for renders (l, rb, Kd, Ks, p dry and wet,
  rho_transmit, D: 12 unknowns; rho_reflect stays fixed, SPEC 5.1) from
  ``WetDry.default()``, LM; wall time of the whole ``fit`` call (compile, solve, standard
  errors) — run first, in a fresh process. The speed targets of issue 10 (the whole
  command, compile against size, one step against the forward, peak memory) are
  ``bench_fit_speed.py``.
- noise: 256², Gaussian noise sigma = 0.01 on the masked targets, free Kd, Ks, p, D
  (7 unknowns); per seed, the largest |error| / reported standard error.
- step: the cost of one step at --step-size (default 1024²) for Adam (value and gradient)
  and LM (residual and 6-column Jacobian, then the 6 x 6 solve), one and two targets:
  the median step time of 8 steps after the first two (for scale: one Adam step of the
  same shading in Mitsuba 3's LLVM backend took 69 ms at 1024² on this machine).
- solvers: free Kd, Ks, p from a perturbed default; each solver's compile and run time,
  the wall time from the first step until the loss first falls to 1e-10 and 1e-14 (from
  the per-step history), the final loss and the worst relative parameter error. Adam gets
  5x the step budget. Single runs, in the order given (the machine is noisy: +-20 %).
"""

import argparse
import dataclasses
import os
import re
import sys
import time

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--parts", default="recovery,noise,solvers,step")
ap.add_argument("--step-size", type=int, default=1024, help="image size of the per-step cost part")
ap.add_argument("--sizes", default="64,128,256,512")
ap.add_argument("--solvers", default="lm,lm-qr,gn,bfgs,gd,adam")
ap.add_argument("--max-steps", type=int, default=200)
ap.add_argument("--seeds", type=int, default=5)
ap.add_argument(
    "--json", action="store_true", help="solvers: write benchmarks/results/bench_fit.json"
)
args = ap.parse_args()

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine  # noqa: E402

import jaxfur  # noqa: E402
from jaxfur.fitting import DEFAULT_FREE, fit  # noqa: E402
from jaxfur.fitting._unknowns import unknowns  # noqa: E402
from jaxfur.render import scene_gbuffer  # noqa: E402
from jaxfur.scene import load_scene  # noqa: E402

TRUTH = jaxfur.preset("tiger")
PARTS = args.parts.split(",")


def problem(n):
    sc = load_scene(None)
    sc.camera = dataclasses.replace(sc.camera, width=n, height=n)
    gb = scene_gbuffer(sc)
    targets = np.stack([np.asarray(jaxfur.shade(gb, TRUTH, sc.lights, fu=f)) for f in (0.0, 1.0)])
    return sc, gb, targets


def value(wd, key):
    return float(getattr(wd.wet if key.startswith("wet.") else wd.dry, key.split(".")[-1]))


def first_time_below(history, level):
    for t, loss in history:
        if loss <= level:
            return t
    return float("inf")


print(f"# bench_fit; {machine()}")
if "recovery" in PARTS:
    sc, gb, targets = problem(256)
    t0 = time.perf_counter()
    res = fit(gb, sc.lights, targets, [0.0, 1.0], jaxfur.WetDry.default(), DEFAULT_FREE)
    wall = time.perf_counter() - t0
    flagged = set(re.findall(r"[A-Za-z_.\[\]0-9]+", " ".join(res.undetermined).replace("·", " ")))
    print(
        f"\n## recovery: 256², {len(res.std_errors)} unknowns, default start, lm: {res.message}, "
        f"{res.steps} steps, wall {wall:.2f} s (compile {res.compile_s:.2f} s, "
        f"solve {res.run_s:.2f} s), loss {res.loss:.1e}\n"
    )
    print("| unknown | truth | fit | rel. error | std. error | reported |")
    print("|---|---:|---:|---:|---:|---|")
    worst = worst_all = 0.0
    for k in res.std_errors:
        t, f = value(TRUTH, k), value(res.params, k)
        rel = abs(f - t) / abs(t)
        named = k in flagged
        worst = worst if named else max(worst, rel)
        worst_all = max(worst_all, rel)
        print(
            f"| {k} | {t:.4g} | {f:.6g} | {rel:.1e} | {res.std_errors[k]:.1e} | "
            f"{'not determined' if named else 'identifiable'} |"
        )
    print(
        f"\nworst relative error: {worst_all:.1e} over all unknowns, {worst:.1e} over those the "
        "report calls determined"
    )
    print("\nreported:\n" + "\n".join(f"- {line}" for line in res.undetermined))

if "noise" in PARTS:
    sc, gb, targets = problem(256)
    mask = np.asarray(gb.mask)
    free = ("Kd", "Ks", "p", "D")
    print("\n## noise sigma = 0.01 at 256², free Kd, Ks, p, D (7 unknowns)\n")
    print("| seed | loss | max abs(error)/std. error | unknowns within 3 std. errors |")
    print("|---:|---:|---:|---:|")
    zs = []
    for seed in range(args.seeds):
        noisy = (
            targets
            + 0.01
            * np.random.default_rng(seed).normal(size=targets.shape).astype(np.float32)
            * mask
        )
        res = fit(gb, sc.lights, noisy, [0.0, 1.0], jaxfur.WetDry.default(), free)
        z = [
            abs(value(res.params, k) - value(TRUTH, k)) / res.std_errors[k] for k in res.std_errors
        ]
        zs += z
        print(f"| {seed} | {res.loss:.3e} | {max(z):.2f} | {sum(v <= 3 for v in z)}/{len(z)} |")
    zs = np.array(zs)
    print(
        f"\nall seeds: {np.mean(zs <= 3) * 100:.0f} % within 3 std. errors, "
        f"{np.mean(zs <= 1) * 100:.0f} % within 1 (Gaussian: 99.7 %, 68 %)"
    )

if "solvers" in PARTS:
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(
        base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0)
    )
    free = ("Kd", "Ks", "p")
    print("\n## solvers x sizes: free Kd, Ks, p (6 unknowns) from a perturbed default\n")
    print(
        "| image | solver | steps | compile s | run s | s to loss 1e-10 | s to 1e-14 "
        "| final loss | worst rel. error |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    ratios, solver_rows = [], []
    for n in (int(s) for s in args.sizes.split(",")):
        sc, gb, targets = problem(n)
        reached = {}
        for solver in args.solvers.split(","):
            steps = args.max_steps * (5 if solver == "adam" else 1)
            res = fit(
                gb, sc.lights, targets, [0.0, 1.0], start, free, solver=solver, max_steps=steps
            )
            worst = max(
                abs(value(res.params, k) - value(TRUTH, k)) / value(TRUTH, k)
                for k in (u.name for u in unknowns(free))
            )
            t10, t14 = first_time_below(res.history, 1e-10), first_time_below(res.history, 1e-14)
            reached[solver] = t10
            solver_rows.append(
                dict(size=n, solver=solver, history=[[float(t), float(v)] for t, v in res.history])
            )
            print(
                f"| {n}² | {solver} | {res.steps} | {res.compile_s:.2f} | {res.run_s:.3f} | "
                f"{t10:.3f} | {t14:.3f} | {res.loss:.2e} | {worst:.1e} |",
                flush=True,
            )
        if "lm" in reached and "adam" in reached:
            ratios.append((n, reached["adam"] / reached["lm"]))
    for n, r in ratios:
        print(f"{n}²: Adam / LM wall time to loss 1e-10 = {r:.1f}x")
    if args.json:
        from _common import write_results

        write_results("bench_fit", dict(machine=machine(), solvers=solver_rows))

if "step" in PARTS:
    n = args.step_size
    sc, gb, targets = problem(n)
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(
        base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0)
    )
    print(f"\n## one step at {n}², free Kd, Ks, p\n")
    print("| solver | targets | compile s | median step ms |")
    print("|---|---:|---:|---:|")
    for solver in ("adam", "lm"):
        for k in (1, 2):
            res = fit(
                gb,
                sc.lights,
                targets[-k:],
                [0.0, 1.0][-k:],
                start,
                ("Kd", "Ks", "p"),
                solver=solver,
                max_steps=10,
            )
            dt = np.diff([h[0] for h in res.history])[2:]
            print(
                f"| {solver} | {k} | {res.compile_s:.2f} | {1e3 * np.median(dt):.1f} |", flush=True
            )
