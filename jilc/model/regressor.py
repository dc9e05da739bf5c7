"""Inverse dynamics as a linear function of the inertial parameters, and its regressor
(docs/model.md#11-identification-of-the-learning-operator).

The joint torques are linear in each link's ten inertial parameters

    pi_i = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)

(Pinocchio's order, ``Inertia.toDynamicParameters``): the mass, the first moment m c
(c the centre of mass from joint i) and the inertia tensor about joint i (not the
COM), all in link i's body frame, which coincides with the world frame at q = 0
(docs/model.md#1-robot). So tau = Y(q, q', q'') pi, and the regressor Y is the
Jacobian of :func:`inverse_dynamics` with respect to pi, exact by ``jax.jacfwd``.

:func:`inverse_dynamics` is a Newton-Euler pass written in (m, m c, I_O) directly
(the kinematics are :func:`jilc.model.dynamics.chain_kinematics`'): linear in pi by
construction, defined at any pi (a zero mass included), and equal to
:func:`jilc.model.dynamics.inverse_dynamics` at the robot's own parameters.
Friction (viscous, coulomb) is taken from the robot; ``friction=True`` appends its 2n
coefficients as parameters too (columns q'_i and sign(q'_i)).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import _linalg as la
from .dynamics import chain_kinematics, friction_entries
from .robot import Robot

__all__ = [
    "PARAMETERS_PER_LINK",
    "inertial_parameters",
    "robot_with_parameters",
    "inverse_dynamics",
    "regressor",
    "friction_parameters",
]

PARAMETERS_PER_LINK = 10  # m, m c (3), I about the joint (6)
_SYM = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))  # I_xx, I_xy, I_yy, I_xz, I_yz, I_zz


def _skew_square(c: np.ndarray) -> np.ndarray:
    """S(c)^T S(c) = |c|^2 I - c c^T for c (..., 3): the parallel-axis term per unit mass."""
    return np.einsum("...k,...k->...", c, c)[..., None, None] * np.eye(3) - c[..., :, None] * c[..., None, :]


def inertial_parameters(robot: Robot) -> np.ndarray:
    """The (n, 10) inertial parameters of ``robot`` (module docstring), one row per link."""
    m = np.asarray(robot.masses, np.float64)
    c = np.asarray(robot.coms, np.float64)
    I_joint = np.asarray(robot.inertias, np.float64) + m[..., None, None] * _skew_square(c)  # parallel axis
    return np.concatenate([m[..., None], m[..., None] * c, np.stack([I_joint[..., a, b] for a, b in _SYM], -1)],
                          axis=-1)


def robot_with_parameters(robot: Robot, pi) -> Robot:
    """``robot``'s kinematics and friction with the links' (n, 10) inertial parameters ``pi``.

    The centre of mass is m c / m and the inertia about it I_O - m S(c)^T S(c); a
    mass <= 0 has no centre of mass, and gives NaN there (:func:`jilc.validate_robot`
    refuses it).
    """
    pi = np.asarray(pi, np.float64)
    m = pi[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        c = pi[..., 1:4] / m[..., None]
    I_joint = np.zeros(pi.shape[:-1] + (3, 3))
    for k, (a, b) in enumerate(_SYM):
        I_joint[..., a, b] = I_joint[..., b, a] = pi[..., 4 + k]
    return robot._replace(masses=m, coms=c, inertias=I_joint - m[..., None, None] * _skew_square(c))


def friction_parameters(robot: Robot) -> np.ndarray:
    """The (2n,) friction coefficients (viscous..., coulomb...) of ``friction=True``."""
    return np.concatenate([np.asarray(robot.viscous, np.float64), np.asarray(robot.coulomb, np.float64)])


def _link_torques(robot: Robot, pi, q: list, qd: list, qdd: list) -> list:
    """Newton-Euler in (m, h = m c, I_O) in the frame of link 1, friction excluded.

    Per link, with a the acceleration of joint i: the net force m a + w' x h + w x (w x h)
    and the net moment about joint i I_O w' + w x I_O w + h x a; then the same backward
    pass as :func:`jilc.model.dynamics.rnea_entries`.
    """
    chain = chain_kinematics(robot, q)
    w = wd = (0.0, 0.0, 0.0)
    a = la.scale(-1.0, chain.gravity)  # gravity as a base acceleration
    wrenches = []
    for i, link in enumerate(chain.links):
        w_prev = w
        w = la.vadd(w, la.scale(qd[i], link.z))
        wd = la.vadd(wd, la.vadd(la.scale(qd[i], la.cross(w_prev, link.z)), la.scale(qdd[i], link.z)))
        m, h_body = pi[i, 0], tuple(pi[i, 1 + k] for k in range(3))
        I_body = [[None] * 3 for _ in range(3)]
        for k, (r, s) in enumerate(_SYM):
            I_body[r][s] = I_body[s][r] = pi[i, 4 + k]
        h = la.matvec(link.R, h_body)
        I_of = lambda v: la.matvec(link.R, la.matvec(I_body, la.matTvec(link.R, v)))  # noqa: E731
        f = la.vadd(la.scale(m, a), la.vadd(la.cross(wd, h), la.cross(w, la.cross(w, h))))
        n = la.vadd(la.vadd(I_of(wd), la.cross(w, I_of(w))), la.cross(h, a))
        wrenches.append((f, n))
        a = la.vadd(a, la.vadd(la.cross(wd, link.r), la.cross(w, la.cross(w, link.r))))  # joint i+1
    tau = [None] * len(chain.links)
    f_next = n_next = (0.0, 0.0, 0.0)
    for i in reversed(range(len(chain.links))):
        f, n = wrenches[i]
        n_next = la.vadd(la.vadd(n, n_next), la.cross(chain.links[i].r, f_next))
        f_next = la.vadd(f, f_next)
        tau[i] = la.dot(chain.links[i].z, n_next)
    return tau


def inverse_dynamics(robot: Robot, pi, q, qd, qdd, friction=None) -> jax.Array:
    """tau = Y(q, q', q'') pi + friction: the joint torques of ``robot``'s chain with the
    inertial parameters ``pi`` (n, 10).

    Args:
      robot: the kinematics (axes, links, gravity); one robot, not a batch.
      pi: (n, 10) inertial parameters (module docstring).
      q, qd, qdd: (..., n).
      friction: None (the robot's own friction) or (2n,) coefficients (viscous..., coulomb...).

    Returns:
      (..., n) [N m].
    """
    n = robot.n
    pi = jnp.asarray(pi)
    qd_l = la.as_list(qd, n)
    tau = _link_torques(robot, pi, la.as_list(q, n), qd_l, la.as_list(qdd, n))
    if friction is None:
        fric = friction_entries(robot, qd_l)
    else:
        friction = jnp.asarray(friction)
        fric = [friction[i] * qd_l[i] + friction[n + i] * jnp.sign(qd_l[i]) for i in range(n)]
    return la.broadcast_vector([la.add(t, f) for t, f in zip(tau, fric)], la.batch_shape(q, qd, qdd))


def regressor(robot: Robot, q, qd, qdd, *, friction: bool = False) -> jax.Array:
    """The joint-torque regressor Y with tau = Y pi (+ the robot's friction unless ``friction``).

    Args:
      robot: the kinematics; its inertial parameters do not enter (Y does not depend on them).
      q, qd, qdd: (..., n).
      friction: also the columns of the 2n friction coefficients, q'_i and sign(q'_i).

    Returns:
      (..., n, 10 n) (+ 2n columns with ``friction``), columns link by link in the
      order of :func:`inertial_parameters`, then viscous..., coulomb...
    """
    return _regressor(robot, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd), friction=friction)


@functools.partial(jax.jit, static_argnames=("friction",))
def _regressor(robot: Robot, q, qd, qdd, *, friction: bool):
    """:func:`regressor`, compiled (eager, the unrolled Newton-Euler pass is thousands of ops)."""
    n = robot.n
    frictionless = robot._replace(viscous=jnp.zeros(n), coulomb=jnp.zeros(n))
    shape = la.batch_shape(q, qd, qdd) + (n, PARAMETERS_PER_LINK * n)
    Y = jax.jacfwd(lambda p: inverse_dynamics(frictionless, p.reshape(n, -1), q, qd, qdd))(
        jnp.zeros(PARAMETERS_PER_LINK * n))
    Y = jnp.broadcast_to(Y, shape)
    if not friction:
        return Y
    Yf = jax.jacfwd(lambda f: inverse_dynamics(frictionless, jnp.zeros((n, PARAMETERS_PER_LINK)), q, qd, qdd, f))(
        jnp.zeros(2 * n))
    return jnp.concatenate([Y, jnp.broadcast_to(Yf, shape[:-1] + (2 * n,))], axis=-1)
