"""Rigid-body dynamics of a revolute chain in pure JAX (paper eqs. 2.1-2.3).

    A(q) q'' + n(q, q') = tau,    n = C(q, q') q' + g(q) + friction(q')

Every public function takes ``q``, ``qd`` (and ``tau``) of shape ``(..., n)`` and
broadcasts over the leading axes, so the same code serves one state, a batch
(no ``vmap`` needed) or a ``vmap``. The robot's fields may carry the same leading
axes (a batch of robots) or none.

Costs per call, n joints: n sin/cos pairs (kinematics; ``_linalg.sincos``, in
plain vectorised arithmetic, and n - 1 of them when the first joint turns about
gravity, since everything is computed in the frame of link 1), the mass matrix
from the link Jacobians, the bias forces by one recursive Newton-Euler pass (no
autodiff), one linear solve (the adjugate for n <= 3: one division; else an
unrolled Cholesky: n square roots, n divisions). The Christoffel form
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
    R: la.Mat  # link orientation R_i (body -> frame of link 1)
    z: la.Vec  # joint axis R_{i-1} e_i
    p: la.Vec  # position of joint i
    r: la.Vec  # vector R_i rho_i, joint i -> joint i+1
    s: la.Vec  # vector R_i c_i, joint i -> centre of mass i


def _pvec(field, i):
    return tuple(la.param(field, i, k) for k in range(3))


_I3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class _Chain(NamedTuple):
    """The chain's kinematics in the frame of link 1 (see :func:`chain_kinematics`)."""

    links: list  # _Link per joint
    gravity: la.Vec  # the gravity vector in that frame


def chain_kinematics(robot: Robot, q: list, trig=None) -> _Chain:
    """Forward kinematics by Rodrigues' formula (docs/model.md#1-robot), in the frame of link 1.

    A(q) and the joint torques are invariant under a rotation of the frame they are
    computed in (they are built from dot and cross products of vectors that all
    rotate together), so the chain is expressed in the frame of link 1, R_1 = I,
    with gravity rotated into it: g_1 = Rot(e_1, q_1)^T g. For a first joint about
    the gravity axis (the paper arm) g_1 = g, and q_1 drops out of the code
    entirely, as it drops out of the physics: one sin/cos pair and every product
    with R_1 less per evaluation.

    ``trig`` optionally gives (cos q_i, sin q_i) per joint, computed once by the caller.
    """
    R, p = _I3, (0.0, 0.0, 0.0)
    links, gravity = [], tuple(la.param(robot.gravity, k) for k in range(3))
    for i in range(len(q)):
        e = _pvec(robot.axes, i)
        z = la.matvec(R, e)
        c, s_ = trig[i] if trig is not None else la.sincos(q[i])
        if i == 0:
            gravity = la.matTvec(la.rodrigues(e, c, s_), gravity)  # R_1^T g; R_1 itself is I here
        else:
            R = la.matmul(R, la.rodrigues(e, c, s_))
        r = la.matvec(R, _pvec(robot.links, i))
        s = la.matvec(R, _pvec(robot.coms, i))
        links.append(_Link(R, z, p, r, s))
        p = la.vadd(p, r)
    return _Chain(links, gravity)


def _inertia_fixed(robot: Robot, i: int, R: la.Mat, v: la.Vec) -> la.Vec:
    """R_i I_i R_i^T v: link i's COM inertia in the fixed frame (that of link 1) times v."""
    I = tuple(tuple(la.param(robot.inertias, i, k, m) for m in range(3)) for k in range(3))
    return la.matvec(R, la.matvec(I, la.matTvec(R, v)))


def mass_matrix_entries(robot: Robot, chain: _Chain) -> list:
    """A(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T (R_i I_i R_i^T) Jw_i (nested entries)."""
    links = chain.links
    n = len(links)
    A = [[0.0] * n for _ in range(n)]
    for i in range(n):
        com = la.vadd(links[i].p, links[i].s)
        m = la.param(robot.masses, i)
        Jv = [la.cross(links[j].z, la.vsub(com, links[j].p)) for j in range(i + 1)]
        IJw = [_inertia_fixed(robot, i, links[i].R, links[j].z) for j in range(i + 1)]
        for j in range(i + 1):
            for k in range(j + 1):
                term = la.add(la.mul(m, la.dot(Jv[j], Jv[k])), la.dot(links[j].z, IJw[k]))
                A[j][k] = la.add(A[j][k], term)
    for j in range(n):
        for k in range(j + 1, n):
            A[j][k] = A[k][j]
    return A


def rnea_entries(robot: Robot, chain: _Chain, qd, qdd, gravity: bool) -> list:
    """Recursive Newton-Euler: joint torques for (q, qd, qdd), friction excluded.

    Form in a fixed frame (that of link 1, see :func:`chain_kinematics`):
    omega_i = omega_{i-1} + z_i qd_i, the joint axis moves with link i-1, so
    d z_i / dt = omega_{i-1} x z_i. Gravity enters as a base
    acceleration -g. ``qd`` or ``qdd`` may be None (zero).
    """
    links = chain.links
    n = len(links)
    w = wd = (0.0, 0.0, 0.0)
    a = la.scale(-1.0, chain.gravity) if gravity else w
    forces = []
    for i in range(n):
        link = links[i]
        w_prev = w
        if qd is not None:
            w = la.vadd(w, la.scale(qd[i], link.z))
            wd = la.vadd(wd, la.scale(qd[i], la.cross(w_prev, link.z)))
        if qdd is not None:
            wd = la.vadd(wd, la.scale(qdd[i], link.z))
        # acceleration of the COM, then of the next joint
        ac = la.vadd(a, la.vadd(la.cross(wd, link.s), la.cross(w, la.cross(w, link.s))))
        a = la.vadd(a, la.vadd(la.cross(wd, link.r), la.cross(w, la.cross(w, link.r))))
        f = la.scale(la.param(robot.masses, i), ac)  # net force on link i
        Iwd = _inertia_fixed(robot, i, link.R, wd)
        Iw = _inertia_fixed(robot, i, link.R, w)
        nc = la.vadd(Iwd, la.cross(w, Iw))  # net moment about the COM
        forces.append((f, nc))
    tau = [None] * n
    f_next = n_next = (0.0, 0.0, 0.0)
    for i in reversed(range(n)):
        link = links[i]
        f, nc = forces[i]
        f_joint = la.vadd(f, f_next)
        # moment about joint i: own + child's, moved from joint i+1 to joint i
        n_joint = la.vadd(
            la.vadd(nc, la.cross(link.s, f)), la.vadd(n_next, la.cross(link.r, f_next))
        )
        tau[i] = la.dot(link.z, n_joint)
        f_next, n_next = f_joint, n_joint
    return tau


def friction_entries(robot: Robot, qd: list) -> list:
    return [
        la.add(
            la.mul(la.param(robot.viscous, i), qd[i]),
            la.mul(la.param(robot.coulomb, i), jnp.sign(qd[i])),
        )
        for i in range(len(qd))
    ]


def mass_matrix(robot: Robot, q) -> jax.Array:
    """Inertia matrix A(q) (the metric tensor of eq. 2.1).

    Args:
      robot: chain parameters.
      q: (..., n) joint angles [rad].

    Returns:
      (..., n, n) symmetric positive-definite matrix [kg m^2].
    """
    n = robot.n
    chain = chain_kinematics(robot, la.as_list(q, n))
    out = la.stack_matrix(la.symmetric(la.tie(la.lower(mass_matrix_entries(robot, chain)))))
    return jnp.broadcast_to(out, la.batch_shape(q) + out.shape[-2:])


def inverse_dynamics(robot: Robot, q, qd, qdd) -> jax.Array:
    """tau = A(q) qdd + n(q, qd), friction included (eq. 2.3).

    Args:
      robot: chain parameters.
      q, qd, qdd: (..., n).

    Returns:
      (..., n) joint torques [N m].
    """
    n = robot.n
    qd_l = la.as_list(qd, n)
    chain = chain_kinematics(robot, la.as_list(q, n))
    tau = rnea_entries(robot, chain, qd_l, la.as_list(qdd, n), gravity=True)
    tau = [la.add(t, f) for t, f in zip(tau, friction_entries(robot, qd_l))]
    return la.broadcast_vector(la.tie(tau), la.batch_shape(q, qd, qdd))


def bias_forces(robot: Robot, q, qd) -> jax.Array:
    """n(q, qd) of eq. 2.3: Coriolis + centrifugal + gravity + friction.

    Args:
      robot: chain parameters.
      q, qd: (..., n).

    Returns:
      (..., n) [N m].
    """
    n = robot.n
    qd_l = la.as_list(qd, n)
    chain = chain_kinematics(robot, la.as_list(q, n))
    tau = rnea_entries(robot, chain, qd_l, None, gravity=True)
    tau = [la.add(t, f) for t, f in zip(tau, friction_entries(robot, qd_l))]
    return la.broadcast_vector(la.tie(tau), la.batch_shape(q, qd))


def gravity_forces(robot: Robot, q) -> jax.Array:
    """Generalised gravity forces g(q) = n(q, 0) without friction.

    Args:
      robot: chain parameters.
      q: (..., n) joint angles [rad].

    Returns:
      (..., n) [N m].
    """
    n = robot.n
    chain = chain_kinematics(robot, la.as_list(q, n))
    return la.broadcast_vector(la.tie(rnea_entries(robot, chain, None, None, gravity=True)), la.batch_shape(q))


def _forward_dynamics(robot: Robot, q: list, qd: list, tau: list) -> list:
    """qdd = A(q)^-1 (tau - n(q, qd)) on nested entries (the hot-path form)."""
    chain = chain_kinematics(robot, q)
    bias = rnea_entries(robot, chain, qd, None, gravity=True)
    fric = friction_entries(robot, qd)
    rhs = [la.sub(la.sub(t, b), f) for t, b, f in zip(tau, bias, fric)]
    # one multi-output fusion up to the solve, one for the solution (see la.tie)
    A_low, rhs = la.tie((la.lower(mass_matrix_entries(robot, chain)), rhs))
    return la.tie(la.spd_solve(la.symmetric(A_low), rhs))


def forward_dynamics(robot: Robot, q, qd, tau) -> jax.Array:
    """Joint accelerations qdd = A(q)^-1 (tau - n(q, qd)).

    Args:
      robot: chain parameters.
      q, qd, tau: (..., n).

    Returns:
      (..., n) [rad/s^2].
    """
    n = robot.n
    qdd = _forward_dynamics(robot, la.as_list(q, n), la.as_list(qd, n), la.as_list(tau, n))
    return la.broadcast_vector(qdd, la.batch_shape(q, qd, tau))


def christoffel_symbols(robot: Robot, q) -> jax.Array:
    """Christoffel symbols of the first kind of A(q), eq. (2.2), by autodiff.

    Gamma[a, b, c] = 1/2 (dA[b, c]/dq_a + dA[c, a]/dq_b - dA[a, b]/dq_c), so that the
    velocity terms of (2.1) are sum_{a,b} Gamma[a, b, c] qd_a qd_b. For one state.

    Args:
      robot: chain parameters.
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

    With this choice dA/dt - 2C is skew-symmetric. For one state.

    Args:
      robot: chain parameters.
      q, qd: (n,) joint angles [rad] and velocities [rad/s].

    Returns:
      (n, n).
    """
    gamma = christoffel_symbols(robot, q)
    return jnp.einsum("abc,b->ca", gamma, jnp.asarray(qd))
