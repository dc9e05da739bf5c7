"""Desired trajectory (3.3) and recurring disturbance (3.7) of the paper."""

from __future__ import annotations

import jax.numpy as jnp

from ._linalg import sincos_of_time

__all__ = ["desired", "disturbance", "PERIOD"]

PERIOD = 2.0 * jnp.pi  # T of (3.3)


def _double_angle(c, s):
    """(cos 2t, sin 2t) from (cos t, sin t): one polynomial evaluation per time instead
    of two (within 3 ulp of NumPy's, tested)."""
    return (c - s) * (c + s), 2.0 * s * c


def desired(t):
    """q_d, q'_d, q''_d of (3.3) at times ``t``.

    Args:
      t: times [s], any shape S.

    Returns:
      (q_d, q'_d, q''_d), each of shape S + (3,) [rad, rad/s, rad/s^2].
    """
    t = jnp.asarray(t)
    c1, s1 = sincos_of_time(t)  # inline arithmetic, not libm calls (_linalg.sincos_of_time)
    c2, s2 = _double_angle(c1, s1)
    q = jnp.stack([4.0 * s1, 2.0 * c1, 0.8 * c2], axis=-1)
    qd = jnp.stack([4.0 * c1, -2.0 * s1, -1.6 * s2], axis=-1)
    qdd = jnp.stack([-4.0 * s1, -2.0 * c1, -3.2 * c2], axis=-1)
    return q, qd, qdd


def disturbance(t):
    """eta(t) of (3.7), a joint-torque disturbance [N m].

    Args:
      t: times [s], any shape S.

    Returns:
      eta of shape S + (3,).
    """
    t = jnp.asarray(t)
    return jnp.stack(
        [
            3.0 * t * jnp.exp(-0.5 * t),
            1.0 - jnp.exp(-4.0 * t) * (1.0 + 4.0 * t),
            0.5 * (1.0 - _double_angle(*sincos_of_time(t))[0]),
        ],
        axis=-1,
    )
