"""Several processes, one computation: thin helpers over ``jax.distributed``.

JAX's multi-controller model: every process runs the same program, calls
:func:`jax.distributed.initialize` before its first computation, and then
``jax.devices()`` lists the devices of every process (``jax.local_devices()``
its own). A jitted function on arrays sharded over a mesh of all devices runs
on all of them at once; each process holds only its own shards. rbx's sweeps
shard their batch axis this way (see :func:`rbx.sweep`).

On one machine, ``initialize(coordinator="127.0.0.1:PORT", num_processes=N,
process_id=i)`` starts N CPU processes talking over local sockets (CPU
collectives by gloo); on a cluster the same call, or a bare
``initialize()`` that reads SLURM's (or Open MPI's) environment, connects
the hosts.
"""

from __future__ import annotations

import numpy as np


def initialize(
    coordinator: str | None = None,
    *,
    num_processes: int | None = None,
    process_id: int | None = None,
):
    """Join (or start) a multi-process JAX run; a no-op when it is already joined.

    Call before any JAX computation. With all three arguments given, they
    are used as they are; with none, JAX detects the cluster (SLURM:
    ``SLURM_JOB_ID``, ``SLURM_NTASKS``, ``SLURM_PROCID``, ``SLURM_STEP_NODELIST``…;
    Open MPI: ``OMPI_COMM_WORLD_*``).

    Args:
        coordinator: ``host:port`` of process 0's coordination service.
        num_processes: number of processes N ≥ 1.
        process_id: this process's index in ``[0, N)``.
    """
    import jax

    if jax.distributed.is_initialized():
        return
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ValueError(
            "coordinator, num_processes and process_id are given together (or none of them, "
            f"to detect a cluster), got coordinator={coordinator!r}, "
            f"num_processes={num_processes!r}, process_id={process_id!r}"
        )
    if all(given):
        if num_processes < 1 or not 0 <= process_id < num_processes:
            raise ValueError(
                f"process_id must lie in [0, num_processes), got process_id={process_id}, "
                f"num_processes={num_processes}"
            )
        jax.distributed.initialize(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
    else:
        jax.distributed.initialize()


def process_index() -> int:
    """This process's index (0 without ``jax.distributed``)."""
    import jax

    return jax.process_index()


def process_count() -> int:
    """Number of processes (1 without ``jax.distributed``)."""
    import jax

    return jax.process_count()


def barrier(name: str):
    """Wait until every process reaches the barrier ``name`` (no-op with one process)."""
    if process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def all_true(mask) -> np.ndarray:
    """Elementwise AND of a boolean array over all processes (same shape everywhere)."""
    mask = np.asarray(mask, dtype=bool)
    if process_count() == 1:
        return mask
    from jax.experimental import multihost_utils

    every = np.asarray(multihost_utils.process_allgather(mask.astype(np.int32)))
    return np.all(every.reshape(process_count(), *mask.shape).astype(bool), axis=0)


def broadcast_text(text: str | None, *, max_bytes: int = 4096) -> str:
    """Process 0's ``text`` on every process (e.g. the path of a run directory)."""
    if process_count() == 1:
        return text
    from jax.experimental import multihost_utils

    buf = np.zeros(max_bytes + 4, np.uint8)
    if process_index() == 0:
        raw = text.encode()
        if len(raw) > max_bytes:
            raise ValueError(f"broadcast_text: {len(raw)} bytes, at most {max_bytes}")
        buf[:4] = np.frombuffer(np.uint32(len(raw)).tobytes(), np.uint8)
        buf[4 : 4 + len(raw)] = np.frombuffer(raw, np.uint8)
    out = np.asarray(multihost_utils.broadcast_one_to_all(buf))
    n = int(np.frombuffer(out[:4].tobytes(), np.uint32)[0])
    return out[4 : 4 + n].tobytes().decode()
