"""How the fit's programs are compiled: XLA's CPU backend with its loop emitters.

XLA's CPU backend emits fused loops two ways: its fusion emitters (the default in this
JAX) and the loop emitters before them (``xla_cpu_use_fusion_emitters = false``). For the
fit's programs (the hoisted ``prepare``, the normal-equations pass: forward tangents in a
loop over row blocks) the older emitters compiled faster and ran faster here (AMD EPYC, 2
cores, JAX 0.10.2; the issue-10 command's problem, 512x384, CIELAB): ``prepare`` 1.32 ->
0.83 s to compile and 58.7 -> 48.4 ms a run, the pass 1.02 -> 0.84 s and 23.5 -> 11.8 ms,
the pass's sums equal to 1.6e-7 relative (float32 rounding). ``shade`` on its own gained
nothing (96.8 / 100.9 ms at 1024², the same image), so only the fit's programs ask for them.

An XLA that no longer knows the option compiles as it does by default; other backends are
left alone.
"""

from __future__ import annotations

import jax

CPU_COMPILE_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def compile_lowered(lowered):
    """``lowered.compile()``, with ``CPU_COMPILE_OPTIONS`` where JAX's default backend is the
    CPU and XLA knows them."""
    if jax.default_backend() != "cpu":
        return lowered.compile()
    try:
        return lowered.compile(compiler_options=CPU_COMPILE_OPTIONS)
    except jax.errors.JaxRuntimeError as e:
        if "No such compile option" not in str(e):
            raise
        return lowered.compile()
