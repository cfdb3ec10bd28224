"""Shared timing helpers for the benchmark scripts (plain scripts, no test runner)."""

import platform
import statistics
import time

import jax


def machine() -> str:
    import os

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    devs = jax.devices()
    return (
        f"{cpu}, {os.cpu_count()} cores, JAX {jax.__version__} on {devs[0].platform} x{len(devs)}"
    )


_PREVIEW = (
    "import sys, jaxfur; print(jaxfur.__file__); from jaxfur.cli import main; "
    "sys.exit(main(sys.argv[1:]))"
)


def preview_fps(root: str, n: int, path: str, frames: int) -> float:
    """``jaxfur preview --offscreen --frames frames --path path`` of the default animal at
    n x n, in its own process with the tree ``root`` first on the path (checked: the
    jaxfur it imported): the fps it prints (render only, the first frame not counted)."""
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        toml = os.path.join(d, "scene.toml")
        with open(toml, "w") as f:
            f.write(f"[camera]\nwidth = {n}\nheight = {n}\n")
        argv = ["preview", "--scene", toml, "--offscreen", "--frames", str(frames)]
        out = subprocess.run(
            [sys.executable, "-c", _PREVIEW, *argv, "--path", path],
            env=dict(os.environ, PYTHONPATH=root),
            cwd=d,  # not a tree: `python -c` puts the cwd first on the path
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    assert os.path.abspath(root) in out.split("\n", 1)[0], out  # the tree it was meant to run
    return float(out.strip().rsplit("fps=", 1)[1])


def timed(fn, *args, repeats=7):
    """(first-call seconds incl. trace+compile, median seconds of ``repeats`` later calls,
    result)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return first, statistics.median(ts), out


def timed_plain(fn, *args, repeats=5):
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def timed_interleaved(fns: dict, repeats=7):
    """For each named zero-argument callable: (first call in seconds with JAX's caches
    cleared, i.e. trace + compile + run; median seconds of later calls; result). The later
    calls are timed round-robin so that the machine's drift hits all variants alike."""
    firsts, outs = {}, {}
    for name, fn in fns.items():
        jax.clear_caches()
        t0 = time.perf_counter()
        outs[name] = jax.block_until_ready(fn())
        firsts[name] = time.perf_counter() - t0
    for fn in fns.values():
        jax.block_until_ready(fn())
    ts = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            ts[name].append(time.perf_counter() - t0)
    return {name: (firsts[name], statistics.median(ts[name]), outs[name]) for name in fns}


def write_results(name: str, data: dict) -> str:
    """``data`` as ``benchmarks/results/<name>.json`` (for plot_error_time.py); its path."""
    import json
    import os

    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"{name}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out + ".tmp", "w") as f:
        json.dump(data, f, indent=1)
    os.replace(out + ".tmp", out)
    return out
