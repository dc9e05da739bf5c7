"""Conjugate gradients for a batch of independent SPD systems, matrix-free (the
norm-optimal law, docs/laws.md#norm-optimal-ilc).

Each run b solves A_b x_b = r_b, A given only as its product ``matvec`` on the whole
batch (vectors are tuples of arrays (..., B): batch axis last). Each run has its own
step sizes and stops on its own relative residual ||r_b - A_b x_b|| <= tol ||r_b||
(x_b = 0 for r_b = 0); the loop ends when every run has, or after ``maxiter`` steps.
:func:`solve_info` also returns each run's relative residual reached (the recurrence's
||r_b|| / ||r_b^0||), which the norm-optimal runs record per trial (``cg_residual``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["dot", "solve", "solve_info"]


def dot(a: tuple, b: tuple) -> jax.Array:
    """Per-run inner product of two tuples of arrays (..., B): (B,)."""
    return sum(jnp.sum((x * y).reshape(-1, x.shape[-1]), axis=0) for x, y in zip(a, b))


def solve(matvec, rhs: tuple, tol: float, maxiter: int) -> tuple:
    """x with matvec(x) = rhs per run, from x = 0 (see the module doc)."""
    return solve_info(matvec, rhs, tol, maxiter)[0]


def solve_info(matvec, rhs: tuple, tol: float, maxiter: int) -> tuple:
    """(x, relative residual (B,)): :func:`solve`'s x and each run's ||r|| / ||rhs|| at
    its end (0 for rhs = 0)."""
    axpy = lambda a, x, y: tuple(a * xi + yi for xi, yi in zip(x, y))  # noqa: E731
    x = tuple(jnp.zeros_like(r) for r in rhs)
    rr = dot(rhs, rhs)
    goal = (tol * tol) * rr

    def running(state):
        k, _, _, _, rr = state
        return (k < maxiter) & jnp.any(rr > goal)

    def body(state):
        k, x, r, d, rr = state
        Ad = matvec(d)
        live = rr > goal  # a converged run takes no more steps
        alpha = jnp.where(live, rr / jnp.where(live, dot(d, Ad), 1.0), 0.0)
        x = axpy(alpha, d, x)
        r = axpy(-alpha, Ad, r)
        rr_new = dot(r, r)
        beta = jnp.where(live, rr_new / jnp.where(live, rr, 1.0), 0.0)
        d = axpy(beta, d, r)
        return k + 1, x, r, d, jnp.where(live, rr_new, rr)

    _, x, _, _, rr_end = jax.lax.while_loop(running, body, (jnp.asarray(0), x, rhs, rhs, rr))
    return x, jnp.sqrt(rr_end / jnp.where(rr > 0, rr, 1.0))
