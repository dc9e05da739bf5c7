"""The convergence factor rho of condition (2.4) / (3.5).

    rho = max_{q in [lo, hi]^n} || I - Ahat(q) A(q)^{-1} ||_2

found by a grid (or, in many dimensions, random) search followed by projected
gradient ascent (optax Adam) from the best points.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .dynamics import mass_matrix
from .robot import Robot

__all__ = ["contraction_factor", "contraction_norm"]


def contraction_norm(robot: Robot, estimate: Robot, q) -> jax.Array:
    """||I - Ahat(q) A(q)^-1||_2 at ``q`` of shape (..., n); returns shape (...)."""
    A = mass_matrix(robot, q)
    Ahat = mass_matrix(estimate, q)
    # Ahat A^-1 = (A^-1 Ahat)^T since A and Ahat are symmetric.
    M = jnp.eye(robot.n) - jnp.swapaxes(jnp.linalg.solve(A, Ahat), -1, -2)
    return jnp.linalg.norm(M, ord=2, axis=(-2, -1))


def _candidates(n: int, lo: float, hi: float, grid: int, max_points: int, seed: int):
    if grid**n <= max_points:
        axis = np.linspace(lo, hi, grid)
        mesh = np.meshgrid(*([axis] * n), indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)
    return np.random.default_rng(seed).uniform(lo, hi, size=(max_points, n))


def contraction_factor(
    robot: Robot,
    estimate: Robot,
    lo: float = -2.0 * math.pi,
    hi: float = 2.0 * math.pi,
    *,
    grid: int = 33,
    max_points: int = 100_000,
    refine: int = 16,
    steps: int = 300,
    learning_rate: float = 0.02,
    seed: int = 0,
) -> float:
    """rho of (2.4): the maximum over the box [lo, hi]^n of ||I - Ahat A^-1||_2.

    Args:
      robot: the true robot (A).
      estimate: the estimated robot (Ahat, the learning operator L).
      lo, hi: the box of joint angles [rad].
      grid: points per axis of the initial grid (random points instead when
        grid**n > max_points).
      max_points: the most points of the initial grid.
      refine: how many of the best grid points to refine by gradient ascent.
      steps, learning_rate: Adam iterations and step size of the refinement.
      seed: the seed of the random points.

    Returns:
      rho as a Python float.
    """
    if not hi > lo:
        raise ValueError(f"contraction_factor: need lo < hi, got lo={lo}, hi={hi}")
    with jax.enable_x64(True):  # float64 for the duration of the call, nothing global
        return _search(robot, estimate, lo, hi, grid, max_points, refine, steps, learning_rate, seed)


def _search(robot, estimate, lo, hi, grid, max_points, refine, steps, learning_rate, seed) -> float:
    """Grid (or random) search, then Adam ascent from the best points."""
    n = robot.n
    points = jnp.asarray(_candidates(n, lo, hi, grid, max_points, seed))
    norm = jax.jit(lambda q: contraction_norm(robot, estimate, q))
    values = norm(points)
    best = int(jnp.argmax(values))
    rho = float(values[best])
    starts = points[jnp.argsort(-values)[:refine]]

    opt = optax.adam(learning_rate)
    loss = lambda q: -jnp.sum(contraction_norm(robot, estimate, q))

    @jax.jit
    def ascend(q):
        def step(carry, _):
            q, state = carry
            g = jax.grad(loss)(q)
            updates, state = opt.update(g, state, q)
            q = jnp.clip(optax.apply_updates(q, updates), lo, hi)
            return (q, state), None

        (q, _), _ = jax.lax.scan(step, (q, opt.init(q)), None, length=steps)
        return q

    refined = norm(ascend(starts))
    refined = jnp.where(jnp.isfinite(refined), refined, -jnp.inf)
    return max(rho, float(jnp.max(refined)))
