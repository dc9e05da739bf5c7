"""Model variants: estimates with per-link errors, batches of them, and estimates built
to a target convergence factor rho (docs/model.md#7-the-estimate-and-the-convergence-factor-rho).

The paper gives rho = 0.9282 for its estimate and nothing else about it. An estimate
here is the true robot with each link's mass, centre of mass and inertia tensor
multiplied by its own factor. Factors may carry a leading batch axis B: the result
is then a batch of robots (fields (B, ...)), which the engine runs as model
variants in one compiled call.
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import mass_matrix
from .robot import FIELD_NDIM, Robot, robot_batch_size

__all__ = ["with_link_errors", "expand", "rho_on_grid", "scale_to_rho"]


def _factors(value, n: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full((n,), float(a))
    if a.shape[-1:] != (n,) or a.ndim > 2:
        raise ValueError(f"{name}: expected {n} factors (one per link) or (B, {n}), got shape {a.shape}")
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        raise ValueError(f"{name}: every factor must be finite and > 0, got {a.tolist()}")
    return a


def with_link_errors(robot: Robot, mass_scale=1.0, com_scale=1.0, inertia_scale=1.0) -> Robot:
    """``robot`` with link i's mass x mass_scale[i], its centre of mass (from joint i)
    x com_scale[i] and its inertia tensor about the COM x inertia_scale[i].

    Each factor is a scalar, (n,) or (B, n), and ``robot`` may be a batch of robots;
    with a batch axis anywhere the result is a batch of B robots.

    Args:
      robot: the :class:`~jilc.Robot` (or a batch of robots) to scale.
      mass_scale: factor on each link's mass.
      com_scale: factor on each link's centre of mass, from joint i.
      inertia_scale: factor on each link's inertia about its centre of mass.

    Returns:
      The scaled :class:`~jilc.Robot`.
    """
    n = robot.n
    m, c, i = (_factors(v, n, k) for v, k in ((mass_scale, "mass_scale"), (com_scale, "com_scale"),
                                                (inertia_scale, "inertia_scale")))
    return robot._replace(masses=np.asarray(robot.masses) * m, coms=np.asarray(robot.coms) * c[..., None],
                          inertias=np.asarray(robot.inertias) * i[..., None, None])


def expand(robot: Robot, B: int) -> Robot:
    """Every field of ``robot`` with the leading batch axis B (shared fields repeated)."""
    return Robot(*[np.broadcast_to(np.asarray(getattr(robot, f), np.float64),
                                   (B,) + np.shape(getattr(robot, f))[-d:] if d else (B,))
                   for f, d in FIELD_NDIM.items()])


def _grid(n: int, points: int) -> np.ndarray:
    """Joint angles of a grid over one period [-pi, pi)^n (A(q) is 2 pi periodic)."""
    axis = np.linspace(-math.pi, math.pi, points, endpoint=False)
    return np.asarray(list(itertools.product(axis, repeat=n)))


@jax.jit
def _norms(robot: Robot, estimate: Robot, q) -> jax.Array:
    """||I - Ahat A^-1||_2 for every (variant, grid point): robots (B, ...), q (G, n)."""
    def one(r, e):
        A, Ahat = mass_matrix(r, q), mass_matrix(e, q)
        M = jnp.eye(q.shape[-1]) - jnp.swapaxes(jnp.linalg.solve(A, Ahat), -1, -2)
        return jnp.max(jnp.linalg.norm(M, ord=2, axis=(-2, -1)))
    return jax.vmap(one)(robot, estimate)


def rho_on_grid(robot: Robot, estimate: Robot, points: int = 12) -> np.ndarray:
    """rho of (2.4) on a grid of ``points``^n angles, for B variants at once: (B,).

    ``robot`` and ``estimate`` are batches of B robots (or single robots, B = 1). A
    grid maximum is a lower bound of the true maximum; ``jilc.contraction_factor``
    refines it by gradient ascent (the tests compare the two).
    """
    B = max(robot_batch_size(robot), robot_batch_size(estimate))
    with jax.enable_x64(True):
        return np.asarray(_norms(expand(robot, B), expand(estimate, B), jnp.asarray(_grid(robot.n, points))))


def scale_to_rho(robot: Robot, target: float, mass_scale=1.0, com_scale=1.0, inertia_scale=1.0,
                 *, tol: float = 1e-4, points: int = 12, max_power: float = 8.0) -> tuple:
    """Estimates whose rho equals ``target``: the link errors raised to a power s per
    variant, factor**s, with s found by bisection (s = 0 is the exact model, rho = 0).

    Args:
      robot: the true robot (one robot, or a batch of B).
      target: the wanted rho, in (0, 1).
      mass_scale, com_scale, inertia_scale: the direction of the errors, (n,) or (B, n)
        factors as in :func:`with_link_errors`.
      tol: bisection tolerance on rho.

    Returns:
      (estimates, rho, reached): a batch of B robots, their rho (B,) and a (B,) bool
      that is False where no power up to ``max_power`` reaches the target.
    """
    if not (np.isfinite(target) and 0.0 < target < 1.0):
        raise ValueError(f"target_rho: must be in (0, 1), got {target!r}")
    n = robot.n
    logs = [np.log(np.atleast_2d(_factors(v, n, k))) for v, k in
            ((mass_scale, "mass_scale"), (com_scale, "com_scale"), (inertia_scale, "inertia_scale"))]
    B = max(max(x.shape[0] for x in logs), robot_batch_size(robot))
    logs = [np.broadcast_to(x, (B, n)) for x in logs]

    def rho_at(s):
        est = with_link_errors(robot, *(np.exp(s[:, None] * x) for x in logs))
        return rho_on_grid(robot, est, points)

    lo, hi = np.zeros(B), np.full(B, max_power)
    rho_hi = rho_at(hi)
    reached = rho_hi >= target
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        r = rho_at(mid)
        below = r < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        if np.all(np.abs(r - target)[reached] < tol):
            lo = hi = mid
            break
    s = 0.5 * (lo + hi)
    estimates = with_link_errors(robot, *(np.exp(s[:, None] * x) for x in logs))
    return estimates, rho_on_grid(robot, estimates, points), reached
