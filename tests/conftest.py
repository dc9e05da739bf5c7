"""Suite-wide JAX setup: float64 and two host devices, set here (import jilc sets nothing)."""

import jax

import jilc

jilc.use_host_devices(2)  # the sharding tests need two devices, whatever the core count
jax.config.update("jax_enable_x64", True)
