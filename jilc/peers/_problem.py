"""What both peers compute with: one ILC iteration's batch as plain NumPy arrays.

The peers write the paper arm's dynamics in closed form, as a user who wants speed
would. On the paper's chain (joint axes z, -x, -x) joints 2 and 3 turn about the same
axis of link 1's frame, so with gravity along z, the links' x offsets zero and no
x-products of inertia for links 2 and 3, A(q) is block diagonal, A = diag(A11, M)
with M the 2x2 inertia of a planar two-link arm, and q_1 drops out. In link 1's frame
a vector v = (v_y, v_z) of link i at angle theta (q_2, or q_2 + q_3) reads
e^{-i theta} (v_y + i v_z) as a complex number; from the kinetic energy:

    A11 = K0 + m2 Y2^2 + m3 Y3^2 + Izz_w,2(q2) + Izz_w,3(q2 + q3)
    M   = [[alpha + beta + 2 gamma, beta + gamma], [beta + gamma, beta]],
          gamma(q3) = m3 Re(e^{i q3} kappa), kappa = r2 conj(a3)

(Y_i: the horizontal distance of COM_i from the axis of joint 1; Izz_w(theta) =
Iyy s^2 - 2 Iyz s c + Izz c^2), and n(q, q') from its Christoffel symbols (2.2):

    n1 = (dA11/dq2 q2' + dA11/dq3 q3') q1'
    n2 = -1/2 dA11/dq2 q1'^2 + gamma' (2 q2' q3' + q3'^2) + g2
    n3 = -1/2 dA11/dq3 q1'^2 - gamma' q2'^2 + g3

plus friction. :func:`arm_constants` turns a :class:`jilc.Robot` into the constants
of these formulas and refuses a robot of another structure; :func:`problem` builds
the batch (gains, stop rules, the grid and the time-only signals, tabulated once).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..model.robot import PAPER_AXES

__all__ = ["CONSTANTS", "ILC", "BEA", "CO", "PLACEMENTS", "Problem", "PeerResult", "arm_constants", "problem"]

# The closed form's constants of one arm, in this order (see the module doc).
CONSTANTS = ("K0", "m2", "m3", "P2y", "a2y", "a2z", "r2y", "r2z", "a3y", "a3z",
             "Iyy2", "Izz2", "Iyz2", "Iyy3", "Izz3", "Iyz3", "alpha", "beta", "kr", "ki", "gz",
             "b1", "b2", "b3", "f1", "f2", "f3")
ILC, BEA, CO = 0, 1, 2  # algorithm codes, as the engine's
ALGORITHMS = ("ilc", "bea", "co")
PLACEMENTS = ("torque", "acceleration")  # where the scaled disturbance enters (codes 0, 1)


def arm_constants(robot, name: str = "robot") -> np.ndarray:
    """The closed form's constants (CONSTANTS order) of one robot with the paper arm's structure.

    Args:
      robot: a :class:`jilc.Robot` with unbatched fields: joint axes z, -x, -x (paper
        Table 1), gravity along z, links 1-2 and the COMs of links 2-3 without x
        component, links 2-3 without x-products of inertia (paper_robot, paper_estimate
        and the calibrated model all are).

    Returns:
      (27,) float64.
    """
    f = {k: np.asarray(getattr(robot, k), dtype=np.float64) for k in robot._fields}
    if f["masses"].shape != (3,):
        raise ValueError(f"{name}.masses: the peers take one 3-joint robot (no model variants), "
                         f"got shape {f['masses'].shape}")
    if not np.array_equal(f["axes"], np.asarray(PAPER_AXES)):
        raise ValueError(f"{name}.axes: the peers' closed form needs the paper arm's axes {PAPER_AXES}, "
                         f"got {f['axes'].tolist()}")
    for label, value in ((f"{name}.gravity[0:2]", f["gravity"][:2]), (f"{name}.links[0:2, 0]", f["links"][:2, 0]),
                         (f"{name}.coms[1:3, 0]", f["coms"][1:, 0]),
                         (f"{name}.inertias[1:3, 0, 1:3]", f["inertias"][1:, 0, 1:])):
        if np.any(value != 0.0):
            raise ValueError(f"{label}: the peers' closed form needs zeros here, got {value.tolist()}")
    m1, m2, m3 = f["masses"]
    c1, I1, I2, I3 = f["coms"][0], *f["inertias"]
    (P2y, _), (r2y, r2z), (a2y, a2z), (a3y, a3z) = f["links"][0, 1:], f["links"][1, 1:], f["coms"][1, 1:], f["coms"][2, 1:]
    values = dict(
        K0=I1[2, 2] + m1 * (c1[0] ** 2 + c1[1] ** 2), m2=m2, m3=m3, P2y=P2y, a2y=a2y, a2z=a2z,
        r2y=r2y, r2z=r2z, a3y=a3y, a3z=a3z, Iyy2=I2[1, 1], Izz2=I2[2, 2], Iyz2=I2[1, 2],
        Iyy3=I3[1, 1], Izz3=I3[2, 2], Iyz3=I3[1, 2],
        alpha=m2 * (a2y ** 2 + a2z ** 2) + I2[0, 0] + m3 * (r2y ** 2 + r2z ** 2),
        beta=m3 * (a3y ** 2 + a3z ** 2) + I3[0, 0],
        kr=r2y * a3y + r2z * a3z, ki=r2z * a3y - r2y * a3z, gz=f["gravity"][2],
        b1=f["viscous"][0], b2=f["viscous"][1], b3=f["viscous"][2],
        f1=f["coulomb"][0], f2=f["coulomb"][1], f3=f["coulomb"][2],
    )
    return np.array([values[k] for k in CONSTANTS], dtype=np.float64)


class Problem(NamedTuple):
    """One ILC iteration of B runs for the peers (n = 3 joints, N + 1 samples)."""

    robot: np.ndarray  # (27,) closed-form constants of the true arm
    estimate: np.ndarray  # (27,) of the estimate (Ahat)
    Kp: np.ndarray  # (B, 3, 3) feedback (3.1) [1/s^2]
    Kv: np.ndarray  # (B, 3, 3) [1/s]
    Lp: np.ndarray  # (B, 3, 3) learning (3.2) [1/s^2]
    Lv: np.ndarray  # (B, 3, 3) [1/s]
    diagonal: bool  # every gain matrix is diagonal
    algorithm: np.ndarray  # (B,) int64 code: ILC, BEA, CO
    eps: np.ndarray  # (B,) BEA radius [rad]
    q_min: np.ndarray  # (B, 3) CO box [rad]
    q_max: np.ndarray  # (B, 3)
    guard: float  # divergence guard on |q_i|, |q'_i|
    placement: int  # 0 torque, 1 acceleration
    N: int  # samples t_j = j dt_eff, j = 0..N
    dt_eff: float  # [s]
    substeps: int  # RK4 steps per sample interval
    signals: np.ndarray  # (2 substeps N + 1, 9): q_d, q'_d, scaled eta at t_j + m h / 2

    @property
    def B(self) -> int:
        return int(self.algorithm.shape[0])


class PeerResult(NamedTuple):
    """What one iteration returns per run (docs/model.md#4-one-trial, #5-learning-update)."""

    u_next: np.ndarray  # (B, N+1, 3) u_{k+1} of (3.2); u_k at and after j*
    j_star: np.ndarray  # (B,) int64 first violating sample, N + 1 if none
    stop_joint: np.ndarray  # (B,) int64 joint that cut the trial (0-based), -1 if none
    max_abs_error: np.ndarray  # (B, 3) max |e_i| over the measured samples 0..j*
    error_norm_max: np.ndarray  # (B,) max ||e||_2 over the measured samples
    diverged: np.ndarray  # (B,) bool


def signals(times: np.ndarray, disturbance_scale: float) -> np.ndarray:
    """(len(times), 9): q_d, q'_d of (3.3) and the scaled eta of (3.7) (q''_d is
    (-q_d1, -q_d2, -4 q_d3), so it is not stored)."""
    t = np.asarray(times, dtype=np.float64)
    s, c, s2, c2 = np.sin(t), np.cos(t), np.sin(2.0 * t), np.cos(2.0 * t)
    eta = (3.0 * t * np.exp(-0.5 * t), 1.0 - np.exp(-4.0 * t) * (1.0 + 4.0 * t), 0.5 * (1.0 - c2))
    return np.stack((4.0 * s, 2.0 * c, 0.8 * c2, 4.0 * c, -2.0 * s, -1.6 * s2,
                     *(disturbance_scale * x for x in eta)), axis=-1)


def problem(robot, estimate, gains, algorithms, *, dt: float = 1e-3, T: float = 2.0 * math.pi,
            substeps: int = 1, eps=0.3, bounds=None, co_margin=None, disturbance_scale: float = 1.0,
            placement: str = "torque", divergence_guard: float = 1e4) -> Problem:
    """The batch of one iteration, as :func:`jilc.run_ilc` takes it (B from ``algorithms``).

    Args:
      gains: :class:`jilc.Gains` of (B, 3, 3) (or one set for every run).
      algorithms: B names of "ilc", "bea", "co".
      eps: BEA radius, scalar or (B,). bounds: (q_min, q_max), each (3,) or (B, 3);
        default Q_max = (4, 2, 0.8) + co_margin (default eps), Q_min = -Q_max.
      placement: "torque" or "acceleration" (the output placement is not written).
    """
    from ..engine.gains import gain_matrices

    algorithms = [str(a).lower() for a in algorithms]
    for a in algorithms:
        if a not in ALGORITHMS:
            raise ValueError(f"algorithm: unknown name {a!r}; expected one of {list(ALGORITHMS)}")
    if placement not in PLACEMENTS:
        raise ValueError(f"disturbance_placement: the peers write {list(PLACEMENTS)}, got {placement!r}")
    B = len(algorithms)
    mats = [np.ascontiguousarray(np.broadcast_to(m, (B, 3, 3)), dtype=np.float64) for m in gain_matrices(gains, 3)]
    eps_b = np.broadcast_to(np.asarray(eps, dtype=np.float64), (B,)).copy()
    if bounds is None:
        margin = eps_b if co_margin is None else np.broadcast_to(np.asarray(co_margin, np.float64), (B,))
        q_max = np.array([4.0, 2.0, 0.8]) + margin[:, None]
        q_min = -q_max
    else:
        q_min, q_max = (np.broadcast_to(np.asarray(x, dtype=np.float64), (B, 3)).copy() for x in bounds)
    N = int(round(T / dt))
    substeps = int(substeps)
    if N < 1 or substeps < 1:
        raise ValueError(f"dt, substeps: need T / dt to round to >= 1 sample and substeps >= 1, got {dt}, {substeps}")
    dt_eff = T / N
    half = 0.5 * dt_eff / substeps
    times = (np.arange(N)[:, None] * dt_eff + np.arange(2 * substeps)[None, :] * half).ravel()
    return Problem(
        robot=arm_constants(robot, "robot"), estimate=arm_constants(estimate, "estimate"),
        Kp=mats[0], Kv=mats[1], Lp=mats[2], Lv=mats[3],
        diagonal=all(np.array_equal(m, m * np.eye(3)) for m in mats),
        algorithm=np.array([ALGORITHMS.index(a) for a in algorithms], dtype=np.int64),
        eps=eps_b, q_min=np.ascontiguousarray(q_min), q_max=np.ascontiguousarray(q_max),
        guard=float(divergence_guard), placement=PLACEMENTS.index(placement),
        N=N, dt_eff=dt_eff, substeps=substeps,
        signals=signals(np.append(times, N * dt_eff), float(disturbance_scale)),
    )
