"""Every benchmark script still runs: each at its smallest size and repeat count in a fresh
process (a benchmark sets ``XLA_FLAGS`` and x64 itself), behind ``--extensive`` (the
quickest took 4 s); every script's ``--help`` runs by default."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
HELPERS = {"_common.py", "numpy_fur.py"}  # imported by the scripts, not run
PLOTS = {"plot_error_time.py"}  # draws benchmarks/results/*.json (committed), no timing

# script -> (arguments of its smallest run, quick enough for the default suite)
SMALLEST = {
    "bench_gl.py": (["--size", "16", "--repeats", "1"], False),
    "bench_grad.py": (["--size", "16", "--repeats", "1"], False),
    "bench_adjoint.py": (["--sizes", "16", "--repeats", "1"], False),
    "bench_shade.py": (["--size", "16", "--repeats", "1"], False),
    "bench_render.py": (["--repeats", "1", "--frames", "2"], False),  # fixed sizes (512² up)
    "bench_fit_speed.py": (["--parts", "command", "--runs", "1"], False),  # fixed sizes
    "bench_preview.py": (["--sizes", "32", "--frames", "2", "--repeats", "1"], False),
    "bench_fit.py": (
        ["--parts", "solvers,step", "--sizes", "16", "--solvers", "lm,adam"]
        + ["--max-steps", "3", "--step-size", "16"],
        False,
    ),
}


def _run(script, args, timeout):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    r = subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        cwd=BENCH.parent,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert r.returncode == 0, f"{script} {' '.join(args)}:\n{r.stderr[-3000:]}"
    return r.stdout


SCRIPTS = sorted(s for s in SMALLEST if (BENCH / s).exists())  # (a removed one needs none)


def test_every_script_has_a_smoke_run():
    scripts = {p.name for p in BENCH.glob("*.py")} - HELPERS
    assert scripts <= set(SMALLEST) | PLOTS, "a new benchmark: give it a smallest run here"


@pytest.mark.parametrize("script", SCRIPTS)
def test_help(script):
    out = _run(script, ["--help"], timeout=60)
    assert "usage:" in out and f"benchmarks/{script}" in out  # the docstring's usage line


def test_plot_error_time(tmp_path):
    from PIL import Image

    assert "usage:" in _run("plot_error_time.py", ["--help"], timeout=60)
    out = tmp_path / "e.png"
    assert "wrote" in _run("plot_error_time.py", ["--out", str(out)], timeout=120)
    with Image.open(out) as im:  # four panels, 2 x 2
        w, h = im.size
        assert w > 0 and h > 0 and im.getextrema() != ((255, 255),) * 3  # not blank
    assert not list(tmp_path.glob("*.tmp.png"))


def _smallest():
    return [pytest.param(s, marks=() if SMALLEST[s][1] else pytest.mark.extensive) for s in SCRIPTS]


@pytest.mark.parametrize("script", _smallest())
def test_smallest_run(script):
    out = _run(script, SMALLEST[script][0], timeout=600)
    assert out.startswith(f"# {script[:-3]}")  # the machine line every benchmark prints
    assert "|---" in out  # and at least one table


def test_numpy_baseline_runs_and_is_finite():
    """``numpy_fur`` is the baseline ``bench_shade`` times: the thesis' formulas as
    printed; on a few ordinary pixels its output is finite and non-negative."""
    sys.path.insert(0, str(BENCH))
    try:
        from numpy_fur import shade_numpy
    finally:
        sys.path.remove(str(BENCH))
    rng = np.random.default_rng(0)
    N = np.broadcast_to([0.0, 0.0, 1.0], (2, 3, 3))
    T = np.broadcast_to([1.0, 0.0, 0.2], (2, 3, 3))
    E = np.abs(rng.normal(size=(2, 3, 3))) + [0, 0, 1.0]
    params = dict(
        l=2.4, rb=0.03, rt=0.015, D=5.0, ni=10.0, Kd=1.0, Ks=0.15, p=10.0, rho_reflect=1.0,
        rho_transmit=0.02, rho_surface=0.5, wmin=-0.1, wmax=0.3, s=0.5, Kdskin=1.0,
    )  # fmt: skip
    out = shade_numpy(N, T, E, np.full((2, 3, 3), 0.5), params, [((0.3, 0.4, 0.85), (1, 1, 1))])
    assert out.shape == (2, 3, 3) and out.dtype == np.float32
    assert np.isfinite(out).all() and (out >= 0).all() and out.max() > 0
