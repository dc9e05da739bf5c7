"""Classic fourth-order Runge-Kutta (the paper's ODE4): the one integrator jilc runs.

:func:`rk4_stages` is the step itself. The engine's trial calls it with a staged
vector field (per-stage signals, a known first stage, values one stage hands to
the next); :func:`rk4_step` and :func:`rk4_integrate` are the same step for an
ordinary ``f(t, y, args)``, which the order and DOP853 tests run.
:func:`rk4_scan` is the same tableau with the stage evaluations in a ``lax.scan``, so
the vector field is traced once (the differentiable trial's compile time).

Tableau (docs/model.md#4-one-trial): nodes c = (0, 1/2, 1/2, 1), a_21 = a_32 = 1/2,
a_43 = 1, weights b = (1, 2, 2, 1) / 6.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

__all__ = ["RK4_NODES", "RK4_A", "RK4_B", "rk4_stages", "rk4_scan", "rk4_step", "rk4_integrate"]

RK4_NODES = (0.0, 0.5, 0.5, 1.0)  # c_i: stage i is evaluated at t + c_i h
RK4_A = (0.5, 0.5, 1.0)  # a_{i+1,i}: stage i + 1 is evaluated at y + a h k_i
RK4_B = (1.0 / 6.0, 2.0 / 6.0, 2.0 / 6.0, 1.0 / 6.0)  # b_i


def _axpy(a, x, y):
    """y + a * x over matching pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def rk4_stages(f: Callable, y, h, *, k1=None, y2=None, aux: Any = None):
    """One classic RK4 step of y' = f, with the vector field given per stage.

    Args:
      f: ``f(stage, y, aux) -> (dy, aux)``: the vector field at stage ``stage``
        (0..3, time t + ``RK4_NODES[stage]`` h). ``aux`` is what the previous stage
        returned (``aux`` below for the first stage evaluated): per-stage signals or
        values one stage hands on to the next. Python-level; traced once per stage.
      y: state pytree at t.
      h: () step size.
      k1: f's first stage when the caller already has it (f is then called for
        stages 1..3 only, the first of them with ``aux``).
      y2: the second stage's state y + h/2 k1 when the caller already has it (a
        value it computed with k1, see ``engine/trial.py``); default computed here.
      aux: passed to the first stage evaluated.

    Returns:
      The state at t + h.
    """
    if k1 is None:
        k1, aux = f(0, y, aux)
    k2, aux = f(1, _axpy(0.5 * h, k1, y) if y2 is None else y2, aux)
    k3, aux = f(2, _axpy(0.5 * h, k2, y), aux)
    k4, aux = f(3, _axpy(h, k3, y), aux)
    return jax.tree_util.tree_map(
        lambda yi, a, b, c, d: yi + (h / 6.0) * (a + 2.0 * (b + c) + d), y, k1, k2, k3, k4
    )


def rk4_scan(f: Callable, y, h, steps: int = 1, aux: Any = None):
    """``steps`` classic RK4 steps of y' = f, the 4 ``steps`` stage evaluations in one scan.

    Args:
      f: ``f(r, y, aux) -> (dy, aux)``: the vector field at evaluation r (traced:
        stage r % 4, at t + (r // 4 + RK4_NODES[r % 4]) h), with ``aux`` carried from one
        evaluation to the next (e.g. what the caller keeps of evaluation 0).
      y: state pytree at t.
      h: () step size.
      steps: Python int.
      aux: the first evaluation's ``aux``.

    Returns:
      (the state at t + steps h, the last ``aux``).
    """
    a = jnp.asarray(RK4_A + (0.0,))  # the stage after the last restarts the step
    b = jnp.asarray(RK4_B)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, y)

    def evaluation(c, r):
        y0, yi, acc, aux = c
        i = r % 4
        k, aux = f(r, yi, aux)
        acc = jax.tree_util.tree_map(lambda s, ki: s + b[i] * ki, acc, k)
        end = i == 3
        y0 = jax.tree_util.tree_map(lambda x, s: jnp.where(end, x + h * s, x), y0, acc)
        yi = jax.tree_util.tree_map(lambda x, ki: jnp.where(end, x, x + (a[i] * h) * ki), y0, k)
        acc = jax.tree_util.tree_map(lambda s: jnp.where(end, jnp.zeros_like(s), s), acc)
        return (y0, yi, acc, aux), None

    (y, _, _, aux), _ = jax.lax.scan(evaluation, (y, y, zeros, aux), jnp.arange(4 * steps))
    return y, aux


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
    return rk4_stages(lambda i, y, aux: (f(t + RK4_NODES[i] * h, y, args), aux), y, h)


def rk4_integrate(f: Callable, y0, t0, h, num_steps: int, args=None, save_every: int = 1):
    """Integrate y' = f(t, y, args) with ``num_steps`` RK4 steps of size ``h``.

    A ``lax.scan`` over the steps; the state is saved every ``save_every`` steps.

    Args:
      f, args: as in :func:`rk4_step`.
      y0: initial state pytree at ``t0``.
      t0: () initial time.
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
