"""Classic fourth-order Runge-Kutta (the paper's ODE4) as pure functions."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

__all__ = ["rk4_step", "rk4_integrate"]


def _axpy(a, x, y):
    """y + a * x over matching pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def rk4_step(f: Callable, t, y, h, args=None):
    """One classic RK4 step of y' = f(t, y, args).

    Args:
      f: vector field, pure; ``y`` may be any pytree of arrays.
      t: () time at the start of the step.
      y: state pytree at ``t``.
      h: () step size.
      args: passed through to ``f`` unchanged.

    Returns:
      The state at ``t + h``.
    """
    k1 = f(t, y, args)
    k2 = f(t + 0.5 * h, _axpy(0.5 * h, k1, y), args)
    k3 = f(t + 0.5 * h, _axpy(0.5 * h, k2, y), args)
    k4 = f(t + h, _axpy(h, k3, y), args)
    return jax.tree_util.tree_map(
        lambda yi, a, b, c, d: yi + (h / 6.0) * (a + 2.0 * (b + c) + d), y, k1, k2, k3, k4
    )


def rk4_integrate(f: Callable, y0, t0, h, num_steps: int, args=None, save_every: int = 1):
    """Integrate y' = f(t, y, args) with ``num_steps`` RK4 steps of size ``h``.

    A ``lax.scan`` over the steps; the state is saved every ``save_every`` steps.

    Args:
      f, args: as in :func:`rk4_step`.
      y0: initial state pytree at ``t0``.
      h: () step size.
      num_steps: Python int, a multiple of ``save_every``.
      save_every: Python int.

    Returns:
      (ts, ys): times (num_steps // save_every + 1,) and the states stacked on a new
      leading axis, the initial state first.
    """
    if num_steps % save_every:
        raise ValueError(f"num_steps={num_steps} is not a multiple of save_every={save_every}")
    t0 = jnp.asarray(t0, dtype=jnp.result_type(float))

    def inner(carry, i):
        return (rk4_step(f, t0 + i * h, carry, h, args), None)

    def outer(y, block):
        steps = block * save_every + jnp.arange(save_every)
        y, _ = jax.lax.scan(inner, y, steps)
        return y, y

    _, ys = jax.lax.scan(outer, y0, jnp.arange(num_steps // save_every))
    ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), y0, ys)
    ts = t0 + h * save_every * jnp.arange(num_steps // save_every + 1)
    return ts, ys
