"""Reading values at trace time, when they are known.

The specialisations of ``features.py`` and the validation of ``params.py`` look at values
that are concrete (NumPy or committed JAX arrays, Python numbers) and leave traced values
(inside a user's ``jit``, ``grad`` or ``vmap``) alone: those get the general program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def concrete(x) -> np.ndarray | None:
    """``x`` as a NumPy array if its value is known now, else ``None``."""
    if x is None or isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return None


def to_device(x: np.ndarray | np.generic) -> jax.Array:
    """A NumPy value as a JAX array of the same (canonical) dtype, by a transfer:
    ``jnp.asarray`` of a NumPy array compiles a small program for each new shape and dtype
    (milliseconds each, in every fresh process), ``jax.device_put`` compiles none."""
    return jax.device_put(np.asarray(x))


def as_float(x) -> jax.Array:
    """``x`` as a floating JAX array, keeping an existing floating dtype."""
    if isinstance(x, jax.Array):  # arrays and tracers
        if jnp.issubdtype(x.dtype, jnp.inexact):
            return x
        return jnp.asarray(x, dtype=jnp.result_type(float))
    if isinstance(x, np.ndarray) and np.issubdtype(x.dtype, np.inexact):
        return to_device(x)
    if _real(x) or (isinstance(x, (list, tuple)) and all(_real(v) for v in x)):
        return to_device(np.asarray(x, dtype=jnp.result_type(float)))
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _real(x) -> bool:
    """A Python or NumPy real number (not an array, not complex)."""
    return isinstance(x, (bool, int, float, np.integer, np.floating, np.bool_))
