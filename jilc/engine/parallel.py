"""Placing a batch on devices: the batch axis (always last) sharded over a 1-D mesh.

On CPU, JAX sees one device unless it is told to split the host:
:func:`use_host_devices` does that (the CLI, the bench and the notebook call it;
``import jilc`` does not). Every run of a batch is independent, so sharding the
batch axis needs no communication; a batch whose size is not a multiple of the
device count is padded with copies of its last run, kept inactive, and the padding
is dropped.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["SHARD_BATCH", "HOST_DEVICES_ENV", "use_host_devices", "choose_devices", "Placement"]

SHARD_BATCH = 16  # smaller batches run on one device (measured: 2 devices are 1.2x faster at 8 runs, 1.4x at 32)


HOST_DEVICES_ENV = "JILC_HOST_DEVICES"


def use_host_devices(n: int | None = None) -> int:
    """Split the host CPU into ``n`` JAX devices, so that large batches use every core.

    ``n`` defaults to ``$JILC_HOST_DEVICES``, else the number of cores this process
    may run on. It must be called before JAX starts its CPU backend (before the
    first JAX operation); it sets JAX's ``jax_num_cpu_devices`` option and touches
    no environment variable. ``XLA_FLAGS`` naming
    ``--xla_force_host_platform_device_count`` wins over it. Returns the number of
    devices JAX then has.
    """
    if n is None:
        env = os.environ.get(HOST_DEVICES_ENV)
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        try:
            n = int(env) if env else cores
        except ValueError:
            raise ValueError(f"{HOST_DEVICES_ENV}: must be an integer >= 1, got {env!r}") from None
    if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"host devices: must be an integer >= 1, got {n!r}")
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        try:
            jax.config.update("jax_num_cpu_devices", int(n))
        except RuntimeError:  # the backend has started: fine if it has n devices already
            have = len(jax.devices("cpu"))
            if have != n:
                raise RuntimeError(
                    f"host devices: JAX's CPU backend already started with {have} device(s); "
                    f"call jilc.use_host_devices({n}) before the first JAX operation") from None
    return len(jax.devices())


def choose_devices(batch: int, devices: int | None = None) -> int:
    """How many devices a batch runs on: ``devices``, or all of them for large batches."""
    available = len(jax.devices())
    if devices is None:
        return available if batch >= SHARD_BATCH else 1
    if not (isinstance(devices, (int, np.integer)) and 1 <= devices <= available):
        raise ValueError(f"devices: must be an integer in [1, {available}], got {devices!r}")
    return int(devices)


class Placement:
    """Pads the batch axis to a multiple of the device count and shards it."""

    def __init__(self, batch: int, devices: int = 1):
        self.batch = batch
        self.devices = devices
        self.padded = int(math.ceil(batch / devices) * devices)
        self.mesh = Mesh(np.asarray(jax.devices()[:devices]), ("b",)) if devices > 1 else None

    def _sharding(self, ndim: int):
        spec = PartitionSpec(*([None] * (ndim - 1) + ["b"])) if ndim else PartitionSpec()
        return NamedSharding(self.mesh, spec)

    def put(self, x, fill=None):
        """Pad the last axis (with ``fill``, or copies of the last run) and place it."""
        x = jnp.asarray(x)
        extra = self.padded - self.batch
        if x.ndim and extra:
            tail = (jnp.full(x.shape[:-1] + (extra,), fill, x.dtype) if fill is not None
                    else jnp.repeat(x[..., -1:], extra, axis=-1))
            x = jnp.concatenate([x, tail], axis=-1)
        if self.mesh is None:
            return x
        return jax.device_put(x, self._sharding(x.ndim))

    def zeros(self, shape, dtype):
        """Zeros of ``shape`` (batch axis last, padded) made in place on the devices."""
        shape = tuple(shape[:-1]) + (self.padded,)
        if self.mesh is None:
            return jnp.zeros(shape, dtype)
        return jnp.zeros(shape, dtype, device=self._sharding(len(shape)))

    def put_tree(self, tree):
        return jax.tree_util.tree_map(self.put, tree)

    def take(self, x) -> np.ndarray:
        """Back to the host, padding dropped."""
        x = np.asarray(x)
        return x[..., : self.batch] if x.ndim else x
