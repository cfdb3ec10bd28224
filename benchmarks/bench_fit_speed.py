"""Fit speed (issue 10's targets for fitting): the whole command, compile time against image
size, one LM step against the forward, peak memory.

    python benchmarks/bench_fit_speed.py [--parts command,compile,step,memory] [--runs 3]
                                         [--json] [--baseline OTHER_CHECKOUT]

All targets are the built-in dog rendered with the tiger preset, dry and soaked; free
``Kd, Ks, p`` (dry and wet: 6 unknowns), float32, 2 lights.

- command: ``jaxfur fit`` of two 512x384 targets, the whole process (``/usr/bin/time``-style
  wall time from the parent), cold (an empty compilation cache) and warm (the same cache
  again), ``--runs`` each, medians; beside it the floor a process pays before any fit:
  ``python -c "import jax, jax.numpy, jaxfur.fitting, jaxfur.cli._fit"``. ``--baseline``
  times another checkout in the same rounds (each command a fresh process, a fresh cache
  folder per tree and round).
- compile: in a fresh process per size (no persistent cache), the fit's compile time
  (prepare, the normal-equations pass, the LM update; tracing and lowering included) at
  256², 512² and 1024².
- step: at 1024², the normal-equations pass of one LM step (2 targets) against ``shade``
  of one target, interleaved in one process, medians of 7, and the LM heavy half of the
  previous fit (``jacfwd`` through ``shade`` with the images passed as arguments) for
  reference.
- memory: the peak resident memory of a fresh process fitting at 1024²
  (its own ``resource.getrusage(RUSAGE_SELF).ru_maxrss``).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("--parts", default="command,compile,step,memory")
ap.add_argument("--runs", type=int, default=3)
ap.add_argument("--json", action="store_true", help="write benchmarks/results/bench_fit_speed.json")
ap.add_argument(
    "--baseline",
    metavar="TREE",
    help="command part: also time this other checkout (its native kernel built or copied in), "
    "interleaved round by round with this tree",
)
args = ap.parse_args()
PARTS = args.parts.split(",")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(__file__))
# the commands run as an installed package does: bytecode cached (``pip install`` writes
# it), so PYTHONDONTWRITEBYTECODE (set in some sandboxes) is dropped, or every run compiles
# jaxfur's modules from source (0.15 s here)
DROP = ("JAX_ENABLE_X64", "XLA_FLAGS", "PYTHONDONTWRITEBYTECODE")
ENV = {k: v for k, v in os.environ.items() if k not in DROP}
results = {}

PROBLEM = """
import dataclasses, numpy as np, jaxfur
from jaxfur.render import scene_gbuffer
from jaxfur.scene import load_scene
def problem(w, h):
    sc = load_scene(None)
    sc.camera = dataclasses.replace(sc.camera, width=w, height=h)
    gb = scene_gbuffer(sc)
    truth = jaxfur.preset("tiger")
    tg = np.stack([np.asarray(jaxfur.shade(gb, truth, sc.lights, fu=f)) for f in (0.0, 1.0)])
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(base.dry.replace(Kd=0.8, Ks=0.1, p=15.0),
                          base.wet.replace(Kd=0.5, Ks=0.1, p=5.0))
    return sc, gb, tg, start
"""


def python(code, *argv, env=None):
    """Run ``code`` in a fresh interpreter; (wall seconds, stdout)."""
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", code, *argv],
        cwd=ROOT,
        env=env or ENV,
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        raise SystemExit(r.stderr[-3000:])
    return time.perf_counter() - t0, r.stdout


def machine_line():
    _, out = python(
        "import sys; sys.path.insert(0, 'benchmarks'); from _common import machine; "
        "print(machine())"
    )
    return out.strip()


print(f"# bench_fit_speed; {machine_line()}")

if "command" in PARTS:
    tmp = tempfile.mkdtemp(prefix="bench-fit-")
    scene = os.path.join(tmp, "s.toml")
    with open(scene, "w") as f:
        f.write("[camera]\nwidth = 512\nheight = 384\n")
    python(
        PROBLEM
        + textwrap.dedent(f"""
        sc, gb, tg, start = problem(512, 384)
        for i in range(2):
            np.save("{tmp}/t%d.npy" % i, tg[i])
        """)
    )
    cmd = [
        "fit",
        "--scene",
        scene,
        "--target",
        f"{tmp}/t0.npy:fu=0",
        "--target",
        f"{tmp}/t1.npy:fu=1",
        "--params",
        "Kd,Ks,p",
    ]

    def run(cache, out, tree=ROOT):
        env = dict(ENV, XDG_CACHE_HOME=cache, PYTHONPATH=tree)  # the tree's jaxfur first
        # the command as the tree's executable starts it: ``python -m jaxfur`` is the
        # ``jaxfur`` entry point (``jaxfur._console``); a tree from before it had only
        # ``python -m jaxfur.cli``
        entry = "jaxfur" if os.path.exists(f"{tree}/jaxfur/__main__.py") else "jaxfur.cli"
        argv = [sys.executable, "-m", entry, *cmd, "--out", out]
        t0 = time.perf_counter()
        r = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(r.stderr[-3000:])
        rep = json.load(open(os.path.join(out, "report.json")))
        return wall, rep["compile_seconds"], rep["run_seconds"] + rep["prepare_seconds"]

    trees = {"this tree": ROOT}
    if args.baseline:  # another checkout, run interleaved with this one (round by round)
        trees["baseline"] = os.path.abspath(args.baseline)
    for tree in trees.values():  # each tree's bytecode, as ``pip install`` compiles it
        subprocess.run([sys.executable, "-m", "compileall", "-q", f"{tree}/jaxfur"], check=True)
    imports = [
        python("import jax, jax.numpy, jaxfur.fitting, jaxfur.cli._fit")[0]
        for _ in range(args.runs)
    ]
    rows_of = {t: {"cold": [], "warm": []} for t in trees}
    for i in range(args.runs):
        for t, tree in trees.items():
            cache = os.path.join(tmp, f"cache{i}-{t[0]}")  # cold, then warm: this round's
            for kind in ("cold", "warm"):
                rows_of[t][kind].append(run(cache, os.path.join(tmp, f"{kind}{i}{t[0]}"), tree))
    cold, warm = rows_of["this tree"]["cold"], rows_of["this tree"]["warm"]
    med = lambda rows, j: statistics.median(r[j] for r in rows)  # noqa: E731
    print(f"\n## jaxfur fit, 2 targets 512x384, Kd,Ks,p (6 unknowns), {args.runs} runs\n")
    print("| | wall s (median) | runs | compile s | prepare + solve s |")
    print("|---|---:|---|---:|---:|")
    for t in trees:
        for kind in ("cold", "warm"):
            rows = rows_of[t][kind]
            name = f"{kind} cache" + ("" if t == "this tree" else f" ({t})")
            print(
                f"| {name} | {med(rows, 0):.2f} | {', '.join(f'{r[0]:.2f}' for r in rows)} | "
                f"{med(rows, 1):.2f} | {med(rows, 2):.2f} |"
            )
    print(
        f"| import jax + jaxfur (the floor) | {statistics.median(imports):.2f} | "
        f"{', '.join(f'{t:.2f}' for t in imports)} | | |"
    )
    results["command"] = dict(cold=cold, warm=warm, imports=imports)
    if args.baseline:
        results["command"]["baseline"] = rows_of["baseline"]

if "compile" in PARTS:
    code = PROBLEM + textwrap.dedent("""
        import sys, json
        n = int(sys.argv[1])
        sc, gb, tg, start = problem(n, n)
        res = jaxfur.fit(gb, sc.lights, tg, [0.0, 1.0], start, free=("Kd", "Ks", "p"), max_steps=3)
        print(json.dumps({"compile": res.compile_s, "prepare": res.prepare_s}))
        """)
    print("\n## fit compile time against image size (fresh process each, no persistent cache)\n")
    print("| image | compile s (prepare, pass, LM update: trace + lower + compile) |")
    print("|---|---:|")
    rows = []
    for n in (256, 512, 1024):
        _, out = python(code, str(n))
        c = json.loads(out.strip().splitlines()[-1])["compile"]
        rows.append((n, c))
        print(f"| {n}² | {c:.2f} |", flush=True)
    results["compile"] = rows

if "step" in PARTS:
    code = PROBLEM + textwrap.dedent("""
        import json, time, statistics
        import jax, jax.numpy as jnp
        from jaxfur.fitting._program import Options, Program
        from jaxfur.fitting._unknowns import bounds_plan, start_values, unconstrained, unknowns
        from jaxfur.fitting._residuals import image_residual
        from jaxfur.fitting._identifiability import jacobian_fn
        from jaxfur.fitting._unknowns import natural, to_params
        n = 1024
        sc, gb, tg, start = problem(n, n)
        keys = unknowns(("Kd", "Ks", "p")); plan = bounds_plan(keys, start)
        u0 = unconstrained(start_values(keys, start, [0.0, 1.0]), plan)
        u = {k: jnp.asarray(v, jnp.float32) for k, v in u0.items()}
        m = np.broadcast_to(np.asarray(gb.mask, np.float32), (2, n, n))
        prog = Program(gb, sc.lights, 2, start, keys, [], plan, [False, False], Options())
        state = prog.prepare(np.array([0.0, 1.0]), tg, m)
        r0 = jnp.zeros((2, 3, prog.h_pad, prog.w), jnp.float32)
        fus, one = jnp.array([0.0, 1.0], jnp.float32), jnp.ones((), jnp.float32)
        step = lambda: prog.normal_equations(u, {}, state, r0, fus, one)["G"]
        fwd = jax.jit(lambda g: jaxfur.shade(g, start, sc.lights, fu=0.0))
        def resid(y, a):
            g, t = a
            wd = to_params(natural(y, plan, jnp), start)
            return image_residual(g, wd, sc.lights, t, jnp.array([0.0, 1.0], jnp.float32),
                                  g.mask.astype(jnp.float32))
        old = jacobian_fn(resid, u, (gb, jnp.asarray(tg)))
        fns = {"pass": step, "forward": lambda: fwd(gb), "old": lambda: old(u)[0]}
        for f in fns.values():
            jax.block_until_ready(f())
        ts = {k: [] for k in fns}
        for _ in range(7):
            for k, f in fns.items():
                t0 = time.perf_counter()
                jax.block_until_ready(f())
                ts[k].append(time.perf_counter() - t0)
        print(json.dumps({k: statistics.median(v) for k, v in ts.items()}))
        """)
    _, out = python(code)
    t = json.loads(out.strip().splitlines()[-1])
    print("\n## one LM step at 1024², 6 unknowns, 2 targets (medians of 7, interleaved)\n")
    print("| what | ms | / forward |")
    print("|---|---:|---:|")
    for k, name in (
        ("forward", "forward, 1 target (shade)"),
        ("pass", "LM step: normal-equations pass (hoisted, data as arguments)"),
        ("old", "LM heavy half before: jacfwd through shade, data as arguments"),
    ):
        print(f"| {name} | {1e3 * t[k]:.0f} | {t[k] / t['forward']:.2f} |")
    results["step"] = t

if "memory" in PARTS:
    code = PROBLEM + textwrap.dedent("""
        import resource
        sc, gb, tg, start = problem(1024, 1024)
        res = jaxfur.fit(gb, sc.lights, tg, [0.0, 1.0], start, free=("Kd", "Ks", "p"), max_steps=10)
        print(res.memory["total"], resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
        """)
    _, out = python(code)
    hoisted, peak = (int(v) for v in out.split()[-2:])  # bytes, KiB
    print("\n## peak resident memory of a 1024² fit (fresh process, 2 targets, 6 unknowns)\n")
    print(
        f"peak RSS {peak / 2**20:.2f} GiB (the whole process: JAX, the scene, the G-buffer "
        f"pass, the fit); the state the fit keeps between steps: {hoisted / 2**20:.0f} MiB"
    )
    results["memory"] = dict(peak_kib=peak, hoisted_bytes=hoisted)

if args.json:
    from _common import write_results

    print("wrote", write_results("bench_fit_speed", dict(machine=machine_line(), **results)))
