"""Desired trajectory (3.3) and recurring disturbance (3.7) of the paper."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["desired", "disturbance", "PERIOD"]

PERIOD = 2.0 * jnp.pi  # T of (3.3)


def desired(t):
    """q_d, q'_d, q''_d of (3.3) at times ``t`` (any shape S), each of shape S + (3,)."""
    t = jnp.asarray(t)
    s1, c1 = jnp.sin(t), jnp.cos(t)
    s2, c2 = jnp.sin(2.0 * t), jnp.cos(2.0 * t)
    q = jnp.stack([4.0 * s1, 2.0 * c1, 0.8 * c2], axis=-1)
    qd = jnp.stack([4.0 * c1, -2.0 * s1, -1.6 * s2], axis=-1)
    qdd = jnp.stack([-4.0 * s1, -2.0 * c1, -3.2 * c2], axis=-1)
    return q, qd, qdd


def disturbance(t):
    """eta(t) of (3.7), a joint-torque disturbance [N m], shape S + (3,)."""
    t = jnp.asarray(t)
    return jnp.stack(
        [
            3.0 * t * jnp.exp(-0.5 * t),
            1.0 - jnp.exp(-4.0 * t) * (1.0 + 4.0 * t),
            0.5 * (1.0 - jnp.cos(2.0 * t)),
        ],
        axis=-1,
    )
