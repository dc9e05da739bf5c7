"""The paper arm's dynamics in closed form (paper eqs. 2.1-2.2), for the engine's hot loop.

On the paper's chain (joint axes z, -x, -x, Table 1) joints 2 and 3 turn about the
same axis of link 1's frame. With gravity along z, links 1-2 and the COMs of links
2-3 without x component and links 2-3 without x-products of inertia, A(q) is block
diagonal, A = diag(A11, M) with M the 2x2 inertia of a planar two-link arm, and q_1
drops out. In link 1's frame a vector v = (v_y, v_z) of link i at angle theta (q_2,
or q_2 + q_3) reads e^{-i theta} (v_y + i v_z) as a complex number; from the
kinetic energy:

    A11 = K0 + m2 Y2^2 + m3 Y3^2 + Izz_w,2(q2) + Izz_w,3(q2 + q3)
    M   = [[alpha + beta + 2 gamma, beta + gamma], [beta + gamma, beta]],
          gamma(q3) = m3 Re(e^{i q3} kappa), kappa = r2 conj(a3)

(Y_i: the horizontal distance of COM_i from the axis of joint 1; Izz_w(theta) =
Iyy s^2 - 2 Iyz s c + Izz c^2), and the bias forces from A's Christoffel symbols (2.2):

    n1 = (dA11/dq2 q2' + dA11/dq3 q3') q1'
    n2 = -1/2 dA11/dq2 q1'^2 + gamma' (2 q2' q3' + q3'^2) + g2
    n3 = -1/2 dA11/dq3 q1'^2 - gamma' q2'^2 + g3

(friction apart, :func:`jilc.model.dynamics.friction_entries`). The generic chain
(:mod:`jilc.model.dynamics`: Jacobians and the RNEA) computes the same from any
axes; for this structure the closed form takes about half its arithmetic (101
against 214 flops per evaluation of A, Ahat and the bias forces, sin/cos apart;
tests compare the two). The engine takes it when the robot and the estimate both
have the structure (:func:`mismatch` is None), every run of a batch of them too.

Parameters are Python floats for one concrete robot (so that zeros fold while
tracing, ``_linalg``) or arrays of the batch shape for model variants.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _linalg as la
from .robot import PAPER_AXES, Robot

__all__ = ["CONSTANTS", "ArmTerms", "mismatch", "constants", "arm_terms", "mass_matrix_entries",
           "bias_entries"]

# The closed form's constants of one arm (see the module doc; the peers' order).
CONSTANTS = ("K0", "m2", "m3", "P2y", "a2y", "a2z", "r2y", "r2z", "a3y", "a3z",
             "Iyy2", "Izz2", "Iyz2", "Iyy3", "Izz3", "Iyz3", "alpha", "beta", "kr", "ki", "gz")

# (label, field, index) of the entries the closed form needs to be zero
_ZEROS = (("gravity[0:2]", "gravity", (slice(0, 2),)), ("links[0:2, 0]", "links", (slice(0, 2), 0)),
          ("coms[1:3, 0]", "coms", (slice(1, 3), 0)), ("inertias[1:3, 0, 1:3]", "inertias", (slice(1, 3), 0, slice(1, 3))))


def mismatch(robot: Robot, name: str = "robot") -> str | None:
    """Why the closed form does not describe ``robot`` (one line naming the field), or
    None when it does. A batch of robots (leading axis B) must have the structure in
    every run. Concrete (NumPy) fields only."""
    f = {k: np.asarray(getattr(robot, k), dtype=np.float64) for k in robot._fields}
    if f["masses"].shape[-1:] != (3,):
        return f"{name}.masses: the closed form is the 3-joint paper arm's, got shape {f['masses'].shape}"
    axes = np.broadcast_to(np.asarray(PAPER_AXES), f["axes"].shape)
    if not np.array_equal(f["axes"], axes):
        return f"{name}.axes: the closed form needs the paper arm's axes {PAPER_AXES}"
    for label, field, idx in _ZEROS:
        value = f[field][(Ellipsis,) + idx]
        if np.any(value != 0.0):
            return f"{name}.{label}: the closed form needs zeros here, got {value.tolist()}"
    return None


def constants(robot: Robot) -> dict:
    """The closed form's constants (:data:`CONSTANTS`), each a Python float for one
    concrete robot, else an array of the robot batch's shape."""
    p = lambda field, *idx: la.param(getattr(robot, field), *idx)  # noqa: E731
    m1, m2, m3 = p("masses", 0), p("masses", 1), p("masses", 2)
    c1x, c1y = p("coms", 0, 0), p("coms", 0, 1)
    r2y, r2z, a2y, a2z = p("links", 1, 1), p("links", 1, 2), p("coms", 1, 1), p("coms", 1, 2)
    a3y, a3z = p("coms", 2, 1), p("coms", 2, 2)
    sq = lambda x, y: la.add(la.mul(x, x), la.mul(y, y))  # noqa: E731
    return dict(
        K0=la.add(p("inertias", 0, 2, 2), la.mul(m1, sq(c1x, c1y))), m2=m2, m3=m3, P2y=p("links", 0, 1),
        a2y=a2y, a2z=a2z, r2y=r2y, r2z=r2z, a3y=a3y, a3z=a3z,
        Iyy2=p("inertias", 1, 1, 1), Izz2=p("inertias", 1, 2, 2), Iyz2=p("inertias", 1, 1, 2),
        Iyy3=p("inertias", 2, 1, 1), Izz3=p("inertias", 2, 2, 2), Iyz3=p("inertias", 2, 1, 2),
        alpha=la.total((la.mul(m2, sq(a2y, a2z)), p("inertias", 1, 0, 0), la.mul(m3, sq(r2y, r2z)))),
        beta=la.add(la.mul(m3, sq(a3y, a3z)), p("inertias", 2, 0, 0)),
        kr=la.add(la.mul(r2y, a3y), la.mul(r2z, a3z)), ki=la.sub(la.mul(r2z, a3y), la.mul(r2y, a3z)),
        gz=p("gravity", 2),
    )


class ArmTerms(NamedTuple):
    """The closed form at (q2, q3): A's entries, the derivatives of A11 and gamma, gravity."""

    A11: object
    M22: object
    M23: object
    M33: object
    dA2: object  # dA11 / dq2
    dA3: object  # dA11 / dq3
    gamma_d: object  # dgamma / dq3
    g2: object  # gravity torques
    g3: object


def arm_terms(k: dict, trig2, trig3) -> ArmTerms:
    """The closed form of the arm with constants ``k`` (:func:`constants`) at q2, q3,
    given as (cos, sin) pairs."""
    M, A, S = la.mul, la.add, la.sub
    (c2, s2), (c3, s3) = trig2, trig3
    s23 = A(M(s2, c3), M(c2, s3))  # q2 + q3
    c23 = S(M(c2, c3), M(s2, s3))
    Y2r = A(M(c2, k["a2y"]), M(s2, k["a2z"]))  # COM 2 from joint 2, in link 1's frame
    Z2r = S(M(c2, k["a2z"]), M(s2, k["a2y"]))
    R3y = A(M(c2, k["r2y"]), M(s2, k["r2z"]))  # joint 3 from joint 2
    R3z = S(M(c2, k["r2z"]), M(s2, k["r2y"]))
    W3y = A(M(c23, k["a3y"]), M(s23, k["a3z"]))  # COM 3 from joint 3
    W3z = S(M(c23, k["a3z"]), M(s23, k["a3y"]))
    Y2, Y3 = A(k["P2y"], Y2r), la.total((k["P2y"], R3y, W3y))
    ss2, cc2, sc2 = M(s2, s2), M(c2, c2), M(s2, c2)
    ss3, cc3, sc3 = M(s23, s23), M(c23, c23), M(s23, c23)
    A11 = la.total((k["K0"], M(k["m2"], M(Y2, Y2)), M(k["m3"], M(Y3, Y3)),
                    M(k["Iyy2"], ss2), M(M(-2.0, k["Iyz2"]), sc2), M(k["Izz2"], cc2),
                    M(k["Iyy3"], ss3), M(M(-2.0, k["Iyz3"]), sc3), M(k["Izz3"], cc3)))
    dI2 = A(M(M(2.0, S(k["Iyy2"], k["Izz2"])), sc2), M(M(-2.0, k["Iyz2"]), S(cc2, ss2)))
    dI3 = A(M(M(2.0, S(k["Iyy3"], k["Izz3"])), sc3), M(M(-2.0, k["Iyz3"]), S(cc3, ss3)))
    dA2 = la.total((M(M(2.0, k["m2"]), M(Y2, Z2r)), M(M(2.0, k["m3"]), M(Y3, A(R3z, W3z))), dI2, dI3))
    dA3 = A(M(M(2.0, k["m3"]), M(Y3, W3z)), dI3)
    m3kr, m3ki = M(k["m3"], k["kr"]), M(k["m3"], k["ki"])
    gamma = S(M(m3kr, c3), M(m3ki, s3))
    gamma_d = la.neg(A(M(m3kr, s3), M(m3ki, c3)))
    g2 = A(M(M(k["gz"], k["m2"]), Y2r), M(M(k["gz"], k["m3"]), A(R3y, W3y)))
    g3 = M(M(k["gz"], k["m3"]), W3y)
    beta = k["beta"]
    return ArmTerms(A11, la.total((k["alpha"], beta, M(2.0, gamma))), A(beta, gamma), beta,
                    dA2, dA3, gamma_d, g2, g3)


def mass_matrix_entries(t: ArmTerms) -> list:
    """A(q) as nested entries, its structural zeros as constants (they fold downstream)."""
    return [[t.A11, 0.0, 0.0], [0.0, t.M22, t.M23], [0.0, t.M23, t.M33]]


def bias_entries(t: ArmTerms, qd) -> list:
    """C(q, q') q' + g(q) of (2.1) from the Christoffel symbols (2.2), friction excluded."""
    M, A = la.mul, la.add
    v1, v2, v3 = qd
    w11 = M(v1, v1)
    return [M(A(M(t.dA2, v2), M(t.dA3, v3)), v1),
            la.total((M(t.gamma_d, M(A(M(2.0, v2), v3), v3)), M(-0.5, M(t.dA2, w11)), t.g2)),
            la.total((t.g3, M(-0.5, M(t.dA3, w11)), la.neg(M(t.gamma_d, M(v2, v2)))))]
