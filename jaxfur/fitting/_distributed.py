"""Fits across processes and hosts through JAX's own multi-process runtime.

``jax.distributed`` connects the processes (one coordinator address, a process count and
each process's id, or a cluster's environment: SLURM, Open MPI, ... which
``jax.distributed.initialize()`` reads itself). Each process fits its ``share`` of the
independent fits on its own devices; ``gather`` brings every process's results (small
JSON-able summaries) to all of them through one collective, so process 0 can write the
one ``batch.json``. On CPUs the collectives go through Gloo, which must be chosen before
the backend starts (``initialize`` does it).
"""

from __future__ import annotations

import json

import numpy as np


def initialize(coordinator: str | None, num_processes: int | None, process_id: int | None):
    """Join JAX's multi-process runtime (CPU collectives through Gloo).

    Arguments
    ---------
    coordinator
        Process 0's ``HOST:PORT``; ``None`` (with the other two ``None``): JAX detects a
        cluster environment (SLURM, Open MPI, Kubernetes...).
    num_processes, process_id
        The process count and this process's id.

    Returns
    -------
    ``(process_id, process_count)`` as JAX sees them.
    """
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kw = {}
    if coordinator is not None:
        kw = dict(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
    jax.distributed.initialize(**kw)
    return jax.process_index(), jax.process_count()


def share(n_items: int, process_id: int, n_processes: int) -> list[int]:
    """The items one process takes: every ``n_processes``-th, from its id on (balanced to
    one item; every item in exactly one share).

    Arguments
    ---------
    n_items
        How many items (fits) in all.
    process_id, n_processes
        This process and the count.

    Returns
    -------
    The item indices. An id outside ``[0, n_processes)`` raises ``ValueError``.
    """
    if not (0 <= process_id < n_processes):
        raise ValueError(f"process id {process_id} is not in [0, {n_processes})")
    return list(range(process_id, n_items, n_processes))


def gather(obj) -> list:
    """Every process's object on every process: the JSON bytes padded to one length and
    gathered by ``multihost_utils.process_allgather``.

    Arguments
    ---------
    obj
        A JSON-able object (NaN allowed).

    Returns
    -------
    The objects of all processes, in process order (``[obj]`` for one process).
    """
    import jax
    from jax.experimental import multihost_utils

    if jax.process_count() == 1:
        return [obj]
    data = np.frombuffer(json.dumps(obj, allow_nan=True).encode(), np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(np.array([data.size], np.int32)))
    buf = np.zeros(int(sizes.max()), np.uint8)
    buf[: data.size] = data
    every = np.asarray(multihost_utils.process_allgather(buf))
    return [json.loads(bytes(every[i][: int(sizes[i][0])]).decode()) for i in range(len(every))]


def barrier(name: str) -> None:
    """Wait until every process gets here.

    Arguments
    ---------
    name
        The barrier's name (the same on every process).

    Returns
    -------
    ``None``.
    """
    import jax
    from jax.experimental import multihost_utils

    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)
