"""Placing a batch on devices: the batch axis (always last) sharded over a 1-D mesh.

The same code serves every backend (CPU, GPU) and one process or several
(:mod:`jilc.engine.distributed`). The mesh is the first ``devices`` of
``jax.devices()``; in a multi-process run it is every device of every process, and
each process places its own shards (:meth:`DeviceLayout.put` builds the global array
from the host copy that every process holds) and sees the whole of a result
(:meth:`DeviceLayout.take` gathers the shards of the other processes). Every run of a
batch is independent, so each device runs the trial of its own runs
(``jax.shard_map`` in :func:`jilc.engine.iteration.batched_iteration`), its loop
ending when none of them is alive: no communication inside an iteration. A batch
whose size is not a multiple of the device count is padded with copies of its last
run, kept inactive, and the padding is dropped; so is a large device share whose rows
of floats would take a multiple of ``ALIAS_BYTES`` bytes (:func:`device_share`; the
bounds are in :mod:`jilc.engine.thresholds`). How many devices a batch uses is the
choice of :mod:`jilc.engine.planner`.

On CPU, JAX sees one device unless it is told to split the host:
:func:`use_host_devices` does that (the CLI, the bench and the notebook call it;
``import jilc`` does not). On an accelerator it changes nothing but the CPU
backend's device count, which jilc then does not use.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .runtime import set_small_loop_bytes
from .thresholds import ALIAS_BYTES, ALIAS_MIN_RUNS, ALIAS_PAD_RUNS, HOIST_BYTES

__all__ = ["HOST_DEVICES_ENV", "host_device_count", "set_host_devices", "use_host_devices", "device_share",
           "runs_last", "DeviceLayout"]

HOST_DEVICES_ENV = "JILC_HOST_DEVICES"


def host_device_count(n: int | None = None) -> int:
    """``n``, else ``$JILC_HOST_DEVICES``, else the number of cores this process may run on."""
    if n is None:
        env = os.environ.get(HOST_DEVICES_ENV)
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        try:
            n = int(env) if env else cores
        except ValueError:
            raise ValueError(f"{HOST_DEVICES_ENV}: must be an integer >= 1, got {env!r}") from None
    if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"host devices: must be an integer >= 1, got {n!r}")
    return int(n)


def set_host_devices(n: int | None = None, loop_bytes: int | None = HOIST_BYTES) -> int:
    """Ask JAX's CPU backend for ``n`` devices and for one-kernel loops of up to
    ``loop_bytes`` per iteration (see :func:`use_host_devices`) without starting any
    backend, so that :func:`jilc.engine.distributed.initialize` may still follow.
    Returns ``n``; raises RuntimeError when the CPU backend already started with
    another count."""
    n = host_device_count(n)
    if loop_bytes is not None:
        set_small_loop_bytes(loop_bytes)
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        try:
            jax.config.update("jax_num_cpu_devices", n)
        except RuntimeError:  # the backend has started: fine if it has n devices already
            have = len(jax.local_devices(backend="cpu"))
            if have != n:
                raise RuntimeError(
                    f"host devices: JAX's CPU backend already started with {have} device(s); "
                    f"call jilc.use_host_devices({n}) before the first JAX operation") from None
    return n


def use_host_devices(n: int | None = None, loop_bytes: int | None = HOIST_BYTES) -> int:
    """Split the host CPU into ``n`` JAX devices, so that large batches use every core,
    and let XLA compile a small batch's trial loop into one kernel.

    It must be called before JAX starts its CPU backend (before the first JAX
    operation); it sets JAX's ``jax_num_cpu_devices`` option and adds ``loop_bytes``
    to ``XLA_FLAGS`` (:mod:`jilc.engine.runtime`). ``XLA_FLAGS`` naming
    ``--xla_force_host_platform_device_count`` or ``--xla_backend_extra_options``
    wins over it. It starts the backends, so a multi-process run calls
    :func:`set_host_devices` instead.

    Args:
      n: the number of host devices; default ``$JILC_HOST_DEVICES``, else the number
        of cores this process may run on.
      loop_bytes: the bound under which XLA compiles a loop into one kernel
        (``xla_cpu_small_while_loop_byte_threshold``); None adds nothing to ``XLA_FLAGS``.

    Returns:
      The number of devices JAX then has (on a GPU machine: its GPUs, whatever ``n``).
    """
    set_host_devices(n, loop_bytes)
    return len(jax.devices())


def device_share(batch: int, devices: int = 1, itemsize: int | None = 8) -> int:
    """The runs each device holds: the batch split evenly, rounded up, plus
    ``ALIAS_PAD_RUNS`` where that share has at least ``ALIAS_MIN_RUNS`` runs and a row
    of ``itemsize``-byte floats would take a multiple of ``ALIAS_BYTES`` bytes
    (:mod:`jilc.engine.thresholds`; ``itemsize`` None: never)."""
    share = -(-batch // devices)
    aliased = itemsize is not None and share >= ALIAS_MIN_RUNS and share * itemsize % ALIAS_BYTES == 0
    return share + ALIAS_PAD_RUNS if aliased else share


def runs_last(ndim: int) -> PartitionSpec:
    """The partition of an array of ``ndim`` axes over the mesh axis "b": its last axis
    (the batch) sharded, a scalar replicated."""
    return PartitionSpec(*([None] * (ndim - 1) + ["b"])) if ndim else PartitionSpec()


class DeviceLayout:
    """Pads the batch axis to ``devices`` shares (:func:`device_share`) and shards it."""

    def __init__(self, batch: int, devices: int = 1, device=None, itemsize: int | None = 8):
        """``device``: the one device of an unsharded batch (default JAX's default device);
        ``itemsize``: the bytes of the batch's floats (8: float64, 4: float32; None: no
        padding against 4K aliasing)."""
        self.batch = batch
        self.devices = devices
        self.padded = device_share(batch, devices, itemsize) * devices
        self.mesh = Mesh(np.asarray(jax.devices()[:devices]), ("b",)) if devices > 1 else None
        self.device = device

    def _sharding(self, ndim: int):
        return NamedSharding(self.mesh, runs_last(ndim))

    def put(self, x, fill=None):
        """Pad the last axis (with ``fill``, or copies of the last run) and place it.

        Sharded, the array is built shard by shard from the host copy (no staging on
        one device first; in a multi-process run each process places its own shards).
        """
        if self.mesh is None:
            return jnp.asarray(self._padded(x, fill) if np.ndim(x) else x, device=self.device)
        x = self._padded(np.asarray(x), fill)
        return jax.make_array_from_callback(x.shape, self._sharding(x.ndim), lambda index: x[index])

    def _padded(self, x, fill):
        extra = self.padded - self.batch
        if not (np.ndim(x) and extra):
            return x
        xp = np if isinstance(x, np.ndarray) else jnp
        tail = (xp.full(x.shape[:-1] + (extra,), fill, x.dtype) if fill is not None
                else xp.repeat(x[..., -1:], extra, axis=-1))
        return xp.concatenate([x, tail], axis=-1)

    def zeros(self, shape, dtype):
        """Zeros of ``shape`` (batch axis last, padded) made in place on the devices."""
        shape = tuple(shape[:-1]) + (self.padded,)
        if self.mesh is None:
            return jnp.zeros(shape, dtype, device=self.device)
        return jnp.zeros(shape, dtype, device=self._sharding(len(shape)))

    def put_tree(self, tree):
        return jax.tree_util.tree_map(self.put, tree)

    def take(self, x) -> np.ndarray:
        """Back to the host (every shard, those of other processes too), padding dropped."""
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            x = _replicated(NamedSharding(self.mesh, PartitionSpec()))(x)
            # Wait with Python's lock released, so that the distributed watchdog runs meanwhile
            # (converting an unfinished array to NumPy would wait holding it).
            x = x.block_until_ready().addressable_data(0)
        x = np.asarray(x)
        return x[..., : self.batch] if x.ndim else x


@functools.cache
def _replicated(sharding):
    """The identity, its result replicated on every device of ``sharding`` (a gather)."""
    return jax.jit(lambda x: x, out_shardings=sharding)
