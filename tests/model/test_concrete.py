"""``as_float`` and ``to_device`` (``model._concrete``): NumPy values become JAX arrays by a
transfer, with the dtype, weak type and value ``jnp.asarray`` gives, and without compiling a
program; JAX arrays and tracers are left alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfur.model._concrete import as_float, to_device

VALUES = [
    1.5,
    2,
    True,
    np.float64(0.1),
    np.float32(0.1),
    np.int32(3),
    np.arange(3.0),
    np.arange(3, dtype=np.float16),
    np.arange(3, dtype=np.int64),
    np.ones((2, 3), np.float32),
    [0.5, 0.25],
]


def _expected(x):  # the rule as it was: jnp.asarray, keeping a floating dtype
    if isinstance(x, np.ndarray) and np.issubdtype(x.dtype, np.inexact):
        return jnp.asarray(x)
    return jnp.asarray(x, dtype=jnp.result_type(float))


@pytest.mark.parametrize("x64", [False, True])
@pytest.mark.parametrize("x", VALUES, ids=repr)
def test_as_float_is_jnp_asarray(x, x64):
    with jax.enable_x64(x64):
        got, want = as_float(x), _expected(x)
        assert isinstance(got, jax.Array)
        assert (got.dtype, got.shape, got.weak_type) == (want.dtype, want.shape, want.weak_type)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_jax_arrays_and_tracers_are_left_alone():
    a = jnp.ones(3, jnp.float32)
    assert as_float(a) is a
    assert as_float(jnp.arange(3)).dtype == jnp.result_type(float)

    def f(t):
        assert as_float(t) is t
        return as_float(jnp.int32(1) + t.astype(jnp.int32))  # a traced integer: converted

    assert jax.jit(f)(jnp.float32(2.0)).dtype == jnp.result_type(float)


def test_a_transfer_compiles_nothing():
    """``jnp.asarray`` of a new shape compiles a small program; ``to_device`` does not
    (JAX's compile events, counted)."""
    events = []

    def listen(name, *a, **k):
        if "compile" in name:
            events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        before = len(events)
        to_device(np.ones((7, 5, 3), np.float32))
        as_float(np.ones((7, 5, 2), np.float32))
        as_float(0.125)
        assert len(events) == before
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
