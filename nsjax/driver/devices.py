"""Where a run's seeds go: one device, or the seed axis sharded over several devices, on one
host or on several (JAX's multi-process runtime, ``jax.distributed``).

Seeds never talk to each other, so sharding is a ``jax.shard_map`` over a one-axis mesh
(``"seed"``): each device runs the same vmapped program on its own ``S / D`` seeds, the very
program a process training ``S / D`` seeds alone would run, so per-seed results do not depend
on the number of devices. The env's model data (``mjx.put_model``'s arrays) is a constant of
that program, copied to every device by the compiler; no array placed on one device is passed
in.

With several processes (``initialize_distributed``) the mesh spans every process's devices;
every process builds the same inputs, keeps its own shards, and ``fetch`` gathers whole arrays
(``multihost_utils.process_allgather``) so that process 0 can write the run directory.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "seed"


def initialize_distributed() -> None:
    """``jax.distributed.initialize()`` from the environment: ``NSJAX_COORDINATOR``
    (host:port of process 0), ``NSJAX_NUM_PROCESSES`` and ``NSJAX_PROCESS_ID``; without them
    JAX's own cluster detection (SLURM, Open MPI, TPU pods, Kubernetes) decides. Call it before
    any other JAX call."""
    kw: dict[str, Any] = {}
    if os.environ.get("NSJAX_COORDINATOR"):
        kw = {
            "coordinator_address": os.environ["NSJAX_COORDINATOR"],
            "num_processes": int(os.environ["NSJAX_NUM_PROCESSES"]),
            "process_id": int(os.environ["NSJAX_PROCESS_ID"]),
        }
    # CPU processes exchange the gathered arrays over gloo (accelerators use their own)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(**kw)
    # jax.devices()[0] belongs to process 0: arrays put on "the default device" by the envs
    # (mjx.put_model) and by jax.device_put must land on one of this process's own devices
    jax.config.update("jax_default_device", jax.local_devices()[0])


@dataclasses.dataclass(frozen=True)
class Placement:
    """How the seed axis (axis 0 of every input and output) is laid out on devices."""

    mesh: Mesh | None  # None: one device, plain jit

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.devices.size

    def wrap(self, fn: Callable) -> Callable:
        """``fn`` (a function of seed-stacked arrays, e.g. ``vmap(run_chunk)``) run per device
        on its own seeds; unchanged on one device. Jit the result."""
        if self.mesh is None:
            return fn
        spec = PartitionSpec(AXIS)
        # check_vma off: the seeds never communicate, and scans over a device-varying carry
        # started from constants would otherwise need a pcast in every library loop
        return jax.shard_map(fn, mesh=self.mesh, in_specs=spec, out_specs=spec, check_vma=False)

    def put(self, tree: Any) -> Any:
        """Seed-stacked host arrays (or typed keys) onto the devices, axis 0 split."""
        if self.mesh is None:
            return jax.device_put(tree)
        sharding = NamedSharding(self.mesh, PartitionSpec(AXIS))
        if jax.process_count() == 1:
            return jax.device_put(tree, sharding)

        def one(x):
            if jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key):
                data = np.asarray(jax.random.key_data(x))
                arr = jax.make_array_from_callback(data.shape, sharding, lambda i: data[i])
                return jax.random.wrap_key_data(arr, impl=jax.random.key_impl(x))
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, sharding, lambda i: x[i])

        return jax.tree.map(one, tree)

    def fetch(self, tree: Any) -> Any:
        """Device arrays as whole NumPy arrays on this process."""
        if self.mesh is not None and jax.process_count() > 1:
            from jax.experimental import multihost_utils

            barrier()  # Gloo gives a late process only 30 s to join a collective
            tree = multihost_utils.process_allgather(tree, tiled=True)
        return jax.device_get(tree)


_barriers = [0]


def barrier(timeout_s: float = 3600.0) -> None:
    """Wait until every process of a multi-process run gets here (one compiles or steps more
    slowly than another); at once in a single-process run."""
    if jax.process_count() == 1:
        return
    from jax._src import distributed

    _barriers[0] += 1
    distributed.global_state.client.wait_at_barrier(f"nsjax-{_barriers[0]}", int(timeout_s * 1000))


def writes_files() -> bool:
    """Whether this process writes the run directory (process 0 of a multi-process run)."""
    return jax.process_index() == 0


def choose(seeds: int, devices: int = 0, host_env: bool = False) -> Placement:
    """The placement of ``seeds`` seeds on ``devices`` devices (0: the most of all the devices
    that split the seeds evenly). ``ValueError`` with a fix when it cannot be done."""
    available = jax.device_count()
    if devices < 0 or devices > available:
        raise ValueError(
            f"--devices {devices}: this run sees {available} device(s); pass 1..{available} "
            "or 0 for all of them"
        )
    if devices == 0:
        if host_env:
            devices = 1
        else:
            devices = max(d for d in range(1, available + 1) if seeds % d == 0)
    if devices > 1 and host_env:
        raise ValueError(
            "host envs (walker, ur5, --backend native) step on this process's CPU and cannot be "
            "sharded over devices; pass --devices 1, or use --procs for more cores"
        )
    if seeds % devices:
        raise ValueError(
            f"--seeds {seeds} does not split evenly over --devices {devices}; pass a multiple "
            f"of {devices} seeds, or fewer devices"
        )
    if devices == 1:
        return Placement(mesh=None)
    return Placement(mesh=Mesh(np.asarray(jax.devices()[:devices]), (AXIS,)))
