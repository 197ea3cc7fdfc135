"""Join JAX's distributed runtime when this process is one of several (multi-host runs).

Set JAX_COORDINATOR_ADDRESS (host:port of process 0), JAX_NUM_PROCESSES and JAX_PROCESS_ID,
or launch under SLURM or Open MPI, whose variables `jax.distributed` reads itself. It must
run before anything starts an XLA backend (importing gymnax does), so importing psrl_jax calls it.
"""

from __future__ import annotations

import os

import jax


def initialize() -> bool:
    """Call jax.distributed.initialize() if launched as one of several processes. -> whether it did."""
    env = os.environ
    if env.get("JAX_COORDINATOR_ADDRESS"):
        jax.distributed.initialize(env["JAX_COORDINATOR_ADDRESS"], int(env.get("JAX_NUM_PROCESSES", "1")),
                                   int(env.get("JAX_PROCESS_ID", "0")))
        return True
    if int(env.get("SLURM_NTASKS", "1")) > 1 or int(env.get("OMPI_COMM_WORLD_SIZE", "1")) > 1:
        jax.distributed.initialize()
        return True
    return False
