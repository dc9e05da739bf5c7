"""Rigid-body dynamics of a revolute chain in pure JAX (paper eqs. 2.1-2.3).

    A(q) q'' + n(q, q') = tau,    n = C(q, q') q' + g(q) + friction(q')

Every public function takes ``q``, ``qd`` (and ``tau``) of shape ``(..., n)`` and
broadcasts over the leading axes, so the same code serves one state, a batch
(no ``vmap`` needed) or a ``vmap``. The robot's fields may carry the same leading
axes (a batch of robots) or none.

Costs per call, n joints: n sin/cos pairs (kinematics), the mass matrix from the
link Jacobians, the bias forces by one recursive Newton-Euler pass (no autodiff),
one unrolled Cholesky solve (n square roots, n divisions). The Christoffel form
(2.2), which needs autodiff, is kept apart as an independent check.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import _linalg as la
from .robot import Robot

__all__ = [
    "mass_matrix",
    "bias_forces",
    "gravity_forces",
    "inverse_dynamics",
    "forward_dynamics",
    "christoffel_symbols",
    "coriolis_matrix",
]


class _Link(NamedTuple):
    R: la.Mat  # link orientation R_i (body -> world)
    z: la.Vec  # world joint axis R_{i-1} e_i
    p: la.Vec  # world position of joint i
    r: la.Vec  # world vector R_i rho_i, joint i -> joint i+1
    s: la.Vec  # world vector R_i c_i, joint i -> centre of mass i


def _kinematics(robot: Robot, q: list) -> list:
    """Forward kinematics by Rodrigues' formula (SPEC section 1)."""
    n = len(q)
    one = jnp.ones_like(q[0])
    zero = jnp.zeros_like(q[0])
    R = ((one, zero, zero), (zero, one, zero), (zero, zero, one))
    p = (zero, zero, zero)
    links = []
    for i in range(n):
        e = la.vec(robot.axes[..., i, :])
        z = la.matvec(R, e)
        R = la.matmul(R, la.rodrigues(e, jnp.cos(q[i]), jnp.sin(q[i])))
        r = la.matvec(R, la.vec(robot.links[..., i, :]))
        s = la.matvec(R, la.vec(robot.coms[..., i, :]))
        links.append(_Link(R, z, p, r, s))
        p = la.add(p, r)
    return links


def _inertia_world(robot: Robot, i: int, R: la.Mat, v: la.Vec) -> la.Vec:
    """R_i I_i R_i^T v: link i's COM inertia in world axes times v."""
    I = robot.inertias[..., i, :, :]
    body = la.matTvec(R, v)
    Ib = tuple(
        I[..., k, 0] * body[0] + I[..., k, 1] * body[1] + I[..., k, 2] * body[2]
        for k in range(3)
    )
    return la.matvec(R, Ib)


def _mass_matrix(robot: Robot, links: list) -> list:
    """A(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T (R_i I_i R_i^T) Jw_i (nested entries)."""
    n = len(links)
    A = [[0.0] * n for _ in range(n)]
    for i in range(n):
        com = la.add(links[i].p, links[i].s)
        m = robot.masses[..., i]
        Jv = [la.cross(links[j].z, la.sub(com, links[j].p)) for j in range(i + 1)]
        IJw = [_inertia_world(robot, i, links[i].R, links[j].z) for j in range(i + 1)]
        for j in range(i + 1):
            for k in range(j + 1):
                A[j][k] = A[j][k] + m * la.dot(Jv[j], Jv[k]) + la.dot(links[j].z, IJw[k])
    for j in range(n):
        for k in range(j + 1, n):
            A[j][k] = A[k][j]
    return A


def _rnea(robot: Robot, links: list, qd, qdd, gravity: bool) -> list:
    """Recursive Newton-Euler: joint torques for (q, qd, qdd), friction excluded.

    World-frame form: omega_i = omega_{i-1} + z_i qd_i, the joint axis moves with
    link i-1, so d z_i / dt = omega_{i-1} x z_i. Gravity enters as a base
    acceleration -g. ``qd`` or ``qdd`` may be None (zero).
    """
    n = len(links)
    zero = jnp.zeros_like(links[0].p[0])
    w = (zero, zero, zero)
    wd = (zero, zero, zero)
    if gravity:
        g = la.vec(robot.gravity)
        a = (-g[0] + zero, -g[1] + zero, -g[2] + zero)
    else:
        a = (zero, zero, zero)
    forces = []
    for i in range(n):
        link = links[i]
        w_prev = w
        if qd is not None:
            w = la.add(w, la.scale(qd[i], link.z))
            wd = la.add(wd, la.scale(qd[i], la.cross(w_prev, link.z)))
        if qdd is not None:
            wd = la.add(wd, la.scale(qdd[i], link.z))
        # acceleration of the COM, then of the next joint
        ac = la.add(a, la.add(la.cross(wd, link.s), la.cross(w, la.cross(w, link.s))))
        a = la.add(a, la.add(la.cross(wd, link.r), la.cross(w, la.cross(w, link.r))))
        m = robot.masses[..., i]
        f = la.scale(m, ac)  # net force on link i
        Iwd = _inertia_world(robot, i, link.R, wd)
        Iw = _inertia_world(robot, i, link.R, w)
        nc = la.add(Iwd, la.cross(w, Iw))  # net moment about the COM
        forces.append((f, nc))
    tau = [None] * n
    f_next = (zero, zero, zero)
    n_next = (zero, zero, zero)
    for i in reversed(range(n)):
        link = links[i]
        f, nc = forces[i]
        f_joint = la.add(f, f_next)
        # moment about joint i: own + child's, moved from joint i+1 to joint i
        n_joint = la.add(
            la.add(nc, la.cross(link.s, f)), la.add(n_next, la.cross(link.r, f_next))
        )
        tau[i] = la.dot(link.z, n_joint)
        f_next, n_next = f_joint, n_joint
    return tau


def _friction(robot: Robot, qd: list) -> list:
    return [
        robot.viscous[..., i] * qd[i] + robot.coulomb[..., i] * jnp.sign(qd[i])
        for i in range(len(qd))
    ]


def _as_list(x, n):
    return la.unstack_vector(jnp.asarray(x), n)


def mass_matrix(robot: Robot, q) -> jax.Array:
    """Inertia matrix A(q) (the metric tensor of eq. 2.1).

    Args:
      robot: chain parameters.
      q: (..., n) joint angles [rad].

    Returns:
      (..., n, n) symmetric positive-definite matrix [kg m^2].
    """
    n = robot.n
    links = _kinematics(robot, _as_list(q, n))
    return la.stack_matrix(_mass_matrix(robot, links))


def inverse_dynamics(robot: Robot, q, qd, qdd) -> jax.Array:
    """tau = A(q) qdd + n(q, qd), friction included (eq. 2.3).

    Args:
      q, qd, qdd: (..., n).

    Returns:
      (..., n) joint torques [N m].
    """
    n = robot.n
    qd_l = _as_list(qd, n)
    links = _kinematics(robot, _as_list(q, n))
    tau = _rnea(robot, links, qd_l, _as_list(qdd, n), gravity=True)
    return la.stack_vector([t + f for t, f in zip(tau, _friction(robot, qd_l))])


def bias_forces(robot: Robot, q, qd) -> jax.Array:
    """n(q, qd) of eq. 2.3: Coriolis + centrifugal + gravity + friction.

    Args:
      q, qd: (..., n).

    Returns:
      (..., n) [N m].
    """
    n = robot.n
    qd_l = _as_list(qd, n)
    links = _kinematics(robot, _as_list(q, n))
    tau = _rnea(robot, links, qd_l, None, gravity=True)
    return la.stack_vector([t + f for t, f in zip(tau, _friction(robot, qd_l))])


def gravity_forces(robot: Robot, q) -> jax.Array:
    """Generalised gravity forces g(q) = n(q, 0) without friction, (..., n)."""
    n = robot.n
    links = _kinematics(robot, _as_list(q, n))
    return la.stack_vector(_rnea(robot, links, None, None, gravity=True))


def _forward_dynamics(robot: Robot, q: list, qd: list, tau: list) -> list:
    """qdd = A(q)^-1 (tau - n(q, qd)) on nested entries (the hot-path form)."""
    links = _kinematics(robot, q)
    bias = _rnea(robot, links, qd, None, gravity=True)
    fric = _friction(robot, qd)
    rhs = [t - b - f for t, b, f in zip(tau, bias, fric)]
    return la.cholesky_solve(_mass_matrix(robot, links), rhs)


def forward_dynamics(robot: Robot, q, qd, tau) -> jax.Array:
    """Joint accelerations qdd = A(q)^-1 (tau - n(q, qd)).

    Args:
      q, qd, tau: (..., n).

    Returns:
      (..., n) [rad/s^2].
    """
    n = robot.n
    qdd = _forward_dynamics(robot, _as_list(q, n), _as_list(qd, n), _as_list(tau, n))
    return la.stack_vector(qdd)


def christoffel_symbols(robot: Robot, q) -> jax.Array:
    """Christoffel symbols of the first kind of A(q), eq. (2.2), by autodiff.

    Gamma[a, b, c] = 1/2 (dA[b, c]/dq_a + dA[c, a]/dq_b - dA[a, b]/dq_c), so that the
    velocity terms of (2.1) are sum_{a,b} Gamma[a, b, c] qd_a qd_b. For one state.

    Args:
      q: (n,).

    Returns:
      (n, n, n).
    """
    dA = jax.jacfwd(lambda x: mass_matrix(robot, x))(jnp.asarray(q))  # [i, j, k] = dA_ij/dq_k
    return 0.5 * (
        jnp.transpose(dA, (2, 0, 1))  # [a, b, c] = dA_bc / dq_a
        + jnp.transpose(dA, (1, 2, 0))  # [a, b, c] = dA_ca / dq_b
        - dA  # [a, b, c] = dA_ab / dq_c
    )


def coriolis_matrix(robot: Robot, q, qd) -> jax.Array:
    """C(q, qd) with C[c, a] = sum_b Gamma[a, b, c] qd_b, so C qd = Coriolis terms.

    With this choice dA/dt - 2C is skew-symmetric. For one state: q, qd (n,).
    """
    gamma = christoffel_symbols(robot, q)
    return jnp.einsum("abc,b->ca", gamma, jnp.asarray(qd))
