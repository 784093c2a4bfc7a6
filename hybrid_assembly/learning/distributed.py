"""One training program over several processes (hosts), through JAX's own multi-process runtime.

``hybrid-assembly train`` and ``bench train`` call :func:`initialize` first. It starts
``jax.distributed`` when the environment says the process is one of several:

* ``JAX_COORDINATOR_ADDRESS`` (``host:port`` of process 0), ``JAX_NUM_PROCESSES`` and
  ``JAX_PROCESS_ID``: any launcher (ssh, a container scheduler, a test) sets these three;
* otherwise a SLURM step of several tasks (``SLURM_NTASKS`` > 1, ``srun``) or an Open MPI job
  (``OMPI_COMM_WORLD_SIZE`` > 1): JAX detects the coordinator, count and index itself.

On the CPU the processes talk through Gloo (``jax_cpu_collectives_implementation``), which is
how the tests run two processes on one machine; on GPUs through NCCL. After it, the trainer's
mesh spans the global devices (:func:`hybrid_assembly.learning.train.make_mesh`), so the env
batch (and the evaluation's episodes) are sharded across processes while the learner state
and replay stay replicated, exactly as over the local devices of one process. Every process
runs the same program; only the primary one (:func:`is_primary`, process 0) writes the run
folder's files (config, skill, metrics, TensorBoard, curves, policy snapshots) and prints;
orbax writes each checkpoint from all processes together (each its shards of the env batch).
``scripts/slurm_train.sh`` is the cluster command.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import jax

ADDRESS_VARS = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")
"""The three variables of an explicit launch (all three, or none)."""

_STARTED = False


def requested() -> str | None:
    """How this process was launched as one of several: ``"env"`` (:data:`ADDRESS_VARS`),
    ``"slurm"``, ``"mpi"``, or None for a single process."""
    given = [v for v in ADDRESS_VARS if os.environ.get(v)]
    if given:
        if len(given) != len(ADDRESS_VARS):
            missing = [v for v in ADDRESS_VARS if v not in given]
            raise ValueError(f"a multi-process launch sets {', '.join(ADDRESS_VARS)}; {', '.join(missing)} not set")
        return "env"
    if int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1 and "SLURM_STEP_ID" in os.environ:
        return "slurm"
    if int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1") or 1) > 1:
        return "mpi"
    return None


def initialize(log: Callable[[str], None] = print) -> bool:
    """Start ``jax.distributed`` if the environment asks for it (module doc), before any JAX
    computation; returns whether this process is one of several. Calling it again is a no-op."""
    global _STARTED
    how = requested()
    if how is None:
        return False
    if not _STARTED:
        # Gloo for CPU collectives (the CPU client's default has none across processes); a
        # GPU's collectives are NCCL's whatever this says.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        if how == "env":
            try:
                n, i = int(os.environ["JAX_NUM_PROCESSES"]), int(os.environ["JAX_PROCESS_ID"])
            except ValueError:
                raise ValueError("JAX_NUM_PROCESSES and JAX_PROCESS_ID must be integers") from None
            if not 0 <= i < n:
                raise ValueError(f"JAX_PROCESS_ID={i} must be in 0..JAX_NUM_PROCESSES-1 ({n - 1})")
            jax.distributed.initialize(os.environ["JAX_COORDINATOR_ADDRESS"], num_processes=n, process_id=i)
        else:
            jax.distributed.initialize()
        _STARTED = True
        if is_primary():
            log(f"distributed: {jax.process_count()} processes ({how}), {jax.device_count()} devices in all, "
                f"{jax.local_device_count()} here")
    return jax.process_count() > 1


def is_primary() -> bool:
    """Whether this process writes the run's files (process 0; the only one of a single-process run)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Wait until every process gets here (nothing in a single-process run)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def primary_log(log: Callable[[str], None]) -> Callable[[str], None]:
    """``log`` on the primary process, silent on the others."""
    return log if is_primary() else (lambda s: None)
