"""``_xla.compile_lowered``: the fit's programs compiled with XLA's CPU loop emitters, and
as by default where this XLA does not know the option."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfur.fitting import _xla


class Lowered:
    """Records the options ``compile`` got; ``reject``: the error the first call raises."""

    def __init__(self, reject=None):
        self.calls, self.reject = [], reject

    def compile(self, **kw):
        self.calls.append(kw)
        if self.reject is not None and len(self.calls) == 1:
            raise self.reject
        return "compiled"


def test_the_options_reach_xla_on_the_cpu():
    low = Lowered()
    assert _xla.compile_lowered(low) == "compiled"
    assert low.calls == [{"compiler_options": _xla.CPU_COMPILE_OPTIONS}]


def test_an_xla_without_the_option_compiles_as_by_default():
    err = jax.errors.JaxRuntimeError("INVALID_ARGUMENT: No such compile option: 'x'")
    low = Lowered(reject=err)
    assert _xla.compile_lowered(low) == "compiled"
    assert low.calls == [{"compiler_options": _xla.CPU_COMPILE_OPTIONS}, {}]
    other = Lowered(reject=jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: out of memory"))
    with pytest.raises(jax.errors.JaxRuntimeError, match="RESOURCE_EXHAUSTED"):
        _xla.compile_lowered(other)


def test_this_xla_knows_the_option_and_computes_the_same():
    """The real compile: this JAX's XLA accepts the option (no fallback), and a program with
    a loop, a jvp and transcendentals gives what the default compile gives."""

    def f(x):
        def body(i, acc):
            return acc + jax.jvp(lambda y: jnp.exp(jnp.sin(y * i)), (x,), (jnp.ones_like(x),))[1]

        return jax.lax.fori_loop(0, 4, body, jnp.zeros_like(x))

    x = jnp.linspace(0.0, 1.0, 64, dtype=jnp.float32)
    lowered = jax.jit(f).lower(x)
    lowered.compile(compiler_options=_xla.CPU_COMPILE_OPTIONS)  # raises if unknown
    got = np.asarray(_xla.compile_lowered(lowered)(x))
    want = np.asarray(lowered.compile()(x))
    assert np.allclose(got, want, rtol=1e-6, atol=1e-6)
