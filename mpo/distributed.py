"""Several processes (hosts) running one search: ``jax.distributed`` underneath.

Every process runs the same search loop with the same seed, so the strategy asks for the same
population everywhere; each process trains and scores its own contiguous slice of the members on
its local devices, the fitnesses are gathered (``process_allgather``) before an identical update
everywhere, and only process 0 writes files. The run folder must be on a filesystem every process
reads (to resume from the same checkpoint).

    mpo discover RECIPE --coordinator host0:1234 --num-processes 4 --process-id $RANK
    mpo discover RECIPE --distributed          # jax.distributed's auto-detection (SLURM, TPU pods, ...)

On CPU the processes talk through gloo, which is how the test runs two processes on one machine.
Without ``initialize`` every function here is the one-process identity.
"""

from __future__ import annotations

import numpy as np

_STATE = {"initialized": False}


def initialize(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None) -> None:
    """``jax.distributed.initialize`` (all three None: auto-detection from the cluster's environment)."""
    import jax

    if _STATE["initialized"]:
        return
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU processes need a transport
    except (AttributeError, ValueError):  # pragma: no cover - older or newer jax without the option
        pass
    kwargs = {k: v for k, v in (("coordinator_address", coordinator), ("num_processes", num_processes),
                                ("process_id", process_id)) if v is not None}
    jax.distributed.initialize(**kwargs)
    _STATE["initialized"] = True


def process_count() -> int:
    if not _STATE["initialized"]:
        return 1
    import jax

    return jax.process_count()


def process_index() -> int:
    if not _STATE["initialized"]:
        return 0
    import jax

    return jax.process_index()


def is_writer() -> bool:
    """Only process 0 writes run-folder files."""
    return process_index() == 0


def member_slice(n_members: int) -> slice:
    """This process's contiguous share of ``n_members`` (which every process count must divide)."""
    n, i = process_count(), process_index()
    if n_members % n:
        raise ValueError(f"{n_members} members do not split over {n} processes; choose a population that "
                         f"is a multiple of the process count")
    per = n_members // n
    return slice(i * per, (i + 1) * per)


def gather(local) -> np.ndarray:
    """Every process's ``local`` array, concatenated along the first axis in process order."""
    local = np.asarray(local)
    if process_count() == 1:
        return local
    from jax.experimental import multihost_utils

    if local.dtype == np.float64:  # JAX without x64 would round it to float32: carry the bits as uint32
        bits = np.ascontiguousarray(local).view(np.uint32)
        out = np.asarray(multihost_utils.process_allgather(bits)).astype(np.uint32)
        return out.reshape(-1, *bits.shape[1:]).view(np.float64).reshape(-1, *local.shape[1:])
    return np.asarray(multihost_utils.process_allgather(local)).reshape(-1, *local.shape[1:])


def barrier(name: str) -> None:
    """Wait until every process reaches ``name`` (e.g. process 0 has written the datasets)."""
    if process_count() == 1:
        return
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices(name)
