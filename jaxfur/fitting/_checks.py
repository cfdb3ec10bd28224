"""The checks of a fit's data, and the sharding of a batch of fits: written once, for
``FitProblem`` (behind ``fit`` and ``fit_batch``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P


def check_data(gbuffer, targets, fus, mask, fit_fu):
    targets = np.asarray(targets, np.float32)  # checks on the host: no XLA dispatch yet
    fus = np.asarray(fus, np.float32)
    hw = tuple(gbuffer.normal.shape[-2:])
    per_view = gbuffer.normal.ndim == 4  # one G-buffer per target: several views or cameras
    if targets.ndim != 4 or targets.shape[1:] != (3, *hw):
        raise ValueError(
            f"targets have shape {tuple(targets.shape)}; expected (n, 3, {hw[0]}, {hw[1]})"
        )
    n = targets.shape[0]
    if per_view and gbuffer.normal.shape[0] != n:
        raise ValueError(f"{gbuffer.normal.shape[0]} G-buffers for {n} targets")
    if fus.shape != (n,):
        raise ValueError(f"{n} targets but {fus.shape} wetness values")
    if not np.isfinite(targets).all():
        raise ValueError("a target image holds NaN or Inf pixels")
    m = np.asarray(gbuffer.mask, np.float32) if gbuffer.mask is not None else np.ones(hw)
    m = np.broadcast_to(m, (n, *hw)).astype(np.float32)
    if mask is not None:  # the user's mask narrows the object's: (h, w) or (n, h, w)
        user = np.asarray(mask, np.float32)
        if user.shape not in (hw, (n, *hw)):
            raise ValueError(f"mask has shape {user.shape}; expected {hw} or {(n, *hw)}")
        m = m * user
    if float(m.sum()) == 0:
        raise ValueError("the mask is empty: no pixel to fit")
    fit_fu = [False] * n if fit_fu is None else [bool(v) for v in fit_fu]
    if len(fit_fu) != n:
        raise ValueError(f"fit_fu has {len(fit_fu)} entries for {n} targets")
    return targets, fus, m, tuple(fit_fu), per_view


def check_lights(lights, n, per_view):
    lights = tuple(lights)
    if not lights:
        raise ValueError("fit: no lights")
    if per_view and jnp.ndim(lights[0].direction) == 1:  # one lighting for all views
        lights = tuple(
            jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), li)
            for li in lights
        )
    elif per_view and lights[0].direction.shape[0] != n:
        raise ValueError(f"{lights[0].direction.shape[0]} light sets for {n} targets")
    return lights


def batch_sharding(b: int, shard: bool = True):
    """The ``jax.sharding`` of a batch of ``b`` fits over this process's devices.

    Arguments
    ---------
    b
        The number of fits (the leading axis of the stacked data).
    shard
        ``False``: no sharding.

    Returns
    -------
    A ``NamedSharding`` of the batch axis over ``jax.local_devices()`` (with
    ``jax.distributed`` each process fits its share on its own devices), or ``None`` for
    one device. A batch that does not divide over the devices raises ``ValueError``.
    """
    devices = jax.local_devices()
    if not shard or len(devices) <= 1:
        return None
    if b % len(devices):
        raise ValueError(f"fit_batch: batch of {b} fits is not divisible by {len(devices)} devices")
    return NamedSharding(Mesh(np.array(devices), ("batch",)), P("batch"))
