"""How the fit's programs are compiled: XLA's CPU backend with its loop emitters.

XLA's CPU backend emits fused loops two ways: its fusion emitters (the default in this
JAX) and the loop emitters before them (``xla_cpu_use_fusion_emitters = false``). For the
fit's programs (the hoisted ``prepare``, the normal-equations pass: forward tangents in a
loop over row blocks) the older emitters compiled faster and ran faster on this project's
machine, with the pass's sums equal to float32 rounding; ``shade`` on its own gained
nothing, so only the fit's programs ask for them (the measurements: the README's *Fitting*
section).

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
