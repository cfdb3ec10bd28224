"""Spreading the pixels over devices: rows of the G-buffer sharded with ``jax.sharding``.

Shading is per pixel, so a G-buffer whose rows are split over devices is shaded by a
jit-partitioned program without communication. On a CPU, JAX sees one device unless
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` is set *before JAX starts* (a
library cannot set it on import; the ``jaxfur`` command line does).
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._gbuffer import GBuffer


def shard_rows(gbuffer: GBuffer, devices=None) -> GBuffer:
    """``gbuffer`` with every field split by image rows over ``devices``.

    Arguments:
        gbuffer: the G-buffer to place.
        devices: the devices (default: all of ``jax.devices()``).

    Returns:
        The same G-buffer with its arrays sharded along the row axis (``NamedSharding``).

    Raises:
        ValueError: the image height is not divisible by the number of devices.
    """
    devices = list(jax.devices() if devices is None else devices)
    h = gbuffer.shape[0]
    if h % len(devices):
        raise ValueError(f"shard_rows: image height {h} is not divisible by {len(devices)} devices")
    mesh = Mesh(np.array(devices), ("rows",))
    planar = NamedSharding(mesh, P(None, "rows", None))
    scalar = NamedSharding(mesh, P("rows", None))

    def put(x):
        if x is None:
            return None
        return jax.device_put(x, planar if x.ndim == 3 else scalar)

    return jax.tree_util.tree_map(put, gbuffer, is_leaf=lambda x: x is None)
