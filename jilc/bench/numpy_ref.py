"""Plain-NumPy reference implementation of the engine (docs/model.md, sections 1-6).

This module is the independent check and the benchmark baseline of the JAX engine:
it imports no JAX and shares no code with :mod:`jilc.dynamics`. It works on one
state and one run at a time, in float64, with Python loops over time.

Contents
--------
* Dynamics of a revolute chain (paper eqs. 2.1-2.3), for one state ``q`` of shape
  ``(n,)``: :func:`mass_matrix` (from the link Jacobians, as NumPy matrix
  products), :func:`bias_forces` (a Newton-Euler forward pass written in world
  coordinates as cumulative sums over the links, joint torques by virtual work
  through the same Jacobians), :func:`forward_dynamics`
  (``np.linalg.solve``) and :func:`convergence_factor` (condition 2.4).
* The desired trajectory (3.3), :func:`reference`, and the recurring disturbance
  (3.7), :func:`disturbance`.
* One trial of BEA-ILC, CO-ILC or plain ILC in discrete time, :func:`trial`
  (feedback law 3.1, learning law 3.2, docs/model.md#4-one-trial taken literally), and a
  whole learning run, :func:`run`.

Choices where docs/model.md leaves room (documented again at the functions):

* After the stop sample j* the sampled state is frozen: ``q[j] = q[j*]`` (the
  violating state, which *was* reached) for j > j*; errors after j* are reported as
  zero.
* ``max_abs_error`` / ``error_norm_max`` are maxima over the measured samples
  0..j*, the violating sample included (all samples 0..N when the trial is not
  cut); after a divergence at j*, over the samples j < j* (sample 0 if j* = 0).
* A sampled state that is non-finite, or that exceeds ``divergence_guard`` (in any
  |q_i| or |q'_i|) without violating the constraint, ends the trial as *diverged*
  at that sample (a finite violating state is a cut, whatever its size; the
  constraint); its numbers are those of the last finite sample, never NaN.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "mass_matrix",
    "bias_forces",
    "forward_dynamics",
    "convergence_factor",
    "reference",
    "disturbance",
    "reference_box",
    "TrialResult",
    "trial",
    "run",
]

ALGORITHMS = ("bea", "co", "ilc")


# ---------------------------------------------------------------------------------
# Dynamics (docs/model.md#1-robot; paper eqs. 2.1-2.3)
# ---------------------------------------------------------------------------------


# skew(v).ravel() = v @ _SKEW, so that skew(v) @ x = v x x (cross product).
_SKEW = np.zeros((3, 9))
_SKEW[2, 1], _SKEW[1, 2] = -1.0, 1.0  # row 0: (0, -v2, v1)
_SKEW[2, 3], _SKEW[0, 5] = 1.0, -1.0  # row 1: (v2, 0, -v0)
_SKEW[1, 6], _SKEW[0, 7] = -1.0, 1.0  # row 2: (-v1, v0, 0)


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) matrices S with S @ x = v x x."""
    v = np.asarray(v, dtype=np.float64)
    return (v @ _SKEW).reshape(v.shape[:-1] + (3, 3))


def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Stacked matrix-vector products: (..., a, b) @ (..., b) -> (..., a)."""
    return (A @ x[..., None])[..., 0]


class _Kin(NamedTuple):
    """Kinematics of one state, world coordinates (docs/model.md#1-robot)."""

    R: np.ndarray  # (n, 3, 3) link orientations R_i
    z: np.ndarray  # (n, 3) world joint axes R_{i-1} e_i
    p: np.ndarray  # (n, 3) joint positions p_i
    dr: np.ndarray  # (n, 3, 2) columns R_i rho_i and R_i c_i
    com: np.ndarray  # (n, 3) link centres of mass p_i + R_i c_i
    Jv: np.ndarray  # (n, n, 3) Jv[l, j] = d com_l / d q_j = z_j x (com_l - p_j), j <= l
    Jw: np.ndarray  # (n, n, 3) Jw[l, j] = d w_l / d q'_j = z_j, j <= l


class _Model:
    """A :class:`jilc.Robot` as plain float64 arrays plus constants used per call."""

    def __init__(self, robot):
        self.axes = np.array(robot.axes, dtype=np.float64)
        self.links = np.array(robot.links, dtype=np.float64)
        self.masses = np.array(robot.masses, dtype=np.float64)
        self.coms = np.array(robot.coms, dtype=np.float64)
        self.inertias = np.array(robot.inertias, dtype=np.float64)
        self.gravity = np.array(robot.gravity, dtype=np.float64)
        self.viscous = np.array(robot.viscous, dtype=np.float64)
        self.coulomb = np.array(robot.coulomb, dtype=np.float64)
        n = self.masses.shape[0]
        for name, shape in (("axes", (n, 3)), ("links", (n, 3)), ("coms", (n, 3)),
                            ("inertias", (n, 3, 3)), ("gravity", (3,)),
                            ("viscous", (n,)), ("coulomb", (n,))):  # fmt: skip
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"robot.{name}: expected shape {shape}, got {getattr(self, name).shape}"
                )
        self.n = n
        # Rodrigues: Rot(e, a) = I + sin(a) K + (1 - cos(a)) K^2, K = skew(e).
        self.K = _skew(self.axes)
        self.K2 = self.K @ self.K
        self.links_coms = np.stack((self.links, self.coms), axis=-1)  # (n, 3, 2)
        # lower[l, j] = 1 when joint j moves link l (j <= l).
        self.lower = np.tril(np.ones((n, n)))[:, :, None]

    def same_kinematics(self, other: "_Model") -> bool:
        """Whether ``other`` has the same axes, links and centres of mass."""
        return (
            self.n == other.n
            and np.array_equal(self.axes, other.axes)
            and np.array_equal(self.links, other.links)
            and np.array_equal(self.coms, other.coms)
        )

    def kinematics(self, q: np.ndarray) -> _Kin:
        """R_0 = I, R_i = R_{i-1} Rot(e_i, q_i); z_i = R_{i-1} e_i; p_1 = 0,
        p_{i+1} = p_i + R_i rho_i; COM_i = p_i + R_i c_i; and the link Jacobians."""
        s = np.sin(q)[:, None, None]
        c = np.cos(q)[:, None, None]
        local = np.eye(3) + s * self.K + (1.0 - c) * self.K2
        Rs, zs = [], []
        prev = np.eye(3)
        for i in range(self.n):
            zs.append(prev @ self.axes[i])
            prev = prev @ local[i]
            Rs.append(prev)
        R, z = np.array(Rs), np.array(zs)
        dr = R @ self.links_coms
        p = np.zeros((self.n, 3))
        p[1:] = np.cumsum(dr[:-1, :, 0], axis=0)
        com = p + dr[:, :, 1]
        lever = com[:, None, :] - p[None, :, :]  # (l, j, 3): com_l - p_j
        Jv = _mv(_skew(z)[None], lever) * self.lower
        Jw = z[None, :, :] * self.lower
        return _Kin(R, z, p, dr, com, Jv, Jw)

    def inertia_world(self, kin: _Kin) -> np.ndarray:
        """(n, 3, 3) link inertias about their COMs in world axes, R_i I_i R_i^T."""
        return kin.R @ self.inertias @ np.swapaxes(kin.R, -1, -2)

    def mass_matrix(self, kin: _Kin, Iw=None) -> np.ndarray:
        """A(q) = sum_l m_l Jv_l^T Jv_l + Jw_l^T (R_l I_l R_l^T) Jw_l."""
        if Iw is None:
            Iw = self.inertia_world(kin)
        Jv, Jw = kin.Jv, kin.Jw  # (l, j, 3): row j of Jv_l^T
        M = np.tensordot(self.masses, Jv @ np.swapaxes(Jv, -1, -2), axes=1)
        M = M + np.sum(Jw @ Iw @ np.swapaxes(Jw, -1, -2), axis=0)
        return 0.5 * (M + M.T)

    def bias_forces(self, kin: _Kin, qd: np.ndarray, Iw=None) -> np.ndarray:
        """n(q, q') = C(q, q') q' + g(q) + viscous q' + coulomb sign(q').

        Newton-Euler with q'' = 0 and the base accelerating at -gravity, in world
        coordinates, forward pass as cumulative sums over the chain:
          w_l   = sum_{j<=l} z_j q'_j                          (angular velocity)
          w'_l  = sum_{j<=l} w_j x z_j q'_j                     (angular acceleration)
          a_p,l = -g + sum_{j<l} (w'_j x d_j + w_j x (w_j x d_j)), d_j = R_j rho_j
          a_c,l = a_p,l + w'_l x r_l + w_l x (w_l x r_l),     r_l = R_l c_l
          f_l = m_l a_c,l,   n_l = I_l^w w'_l + w_l x I_l^w w_l   (about COM_l)
        and the joint torques by virtual work (in place of the backward pass):
          tau = sum_l Jv_l^T f_l + Jw_l^T n_l.
        """
        if Iw is None:
            Iw = self.inertia_world(kin)
        zqd = kin.z * qd[:, None]
        w = np.cumsum(zqd, axis=0)
        Sw = _skew(w)
        wd = np.cumsum(_mv(Sw, zqd), axis=0)  # w_{j-1} x z_j q'_j = w_j x z_j q'_j
        W = _skew(wd) + Sw @ Sw  # x -> w' x x + w x (w x x)
        acc = W @ kin.dr  # (n, 3, 2): for d_l and for r_l
        a_p = np.empty_like(w)
        a_p[:] = -self.gravity
        a_p[1:] += np.cumsum(acc[:-1, :, 0], axis=0)
        f = self.masses[:, None] * (a_p + acc[:, :, 1])
        moment = _mv(Iw, wd) + _mv(Sw, _mv(Iw, w))
        tau = np.sum(_mv(kin.Jv, f), axis=0) + np.sum(_mv(kin.Jw, moment), axis=0)
        return tau + self.viscous * qd + self.coulomb * np.sign(qd)


def _state(model: _Model, x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (model.n,):
        raise ValueError(f"{name}: expected shape ({model.n},), got {x.shape}")
    return x


def mass_matrix(robot, q) -> np.ndarray:
    """Inertia matrix A(q) of paper eq. (2.1), shape (n, n), for one state q (n,)."""
    model = _Model(robot)
    return model.mass_matrix(model.kinematics(_state(model, q, "q")))


def bias_forces(robot, q, qd) -> np.ndarray:
    """n(q, q') of paper eq. (2.1): Coriolis/centrifugal + gravity + viscous q' +
    coulomb sign(q'), shape (n,), for one state."""
    model = _Model(robot)
    q = _state(model, q, "q")
    return model.bias_forces(model.kinematics(q), _state(model, qd, "qd"))


def forward_dynamics(robot, q, qd, tau) -> np.ndarray:
    """q'' = A(q)^{-1} (tau - n(q, q')), shape (n,), for one state."""
    model = _Model(robot)
    q = _state(model, q, "q")
    kin = model.kinematics(q)
    Iw = model.inertia_world(kin)
    M = model.mass_matrix(kin, Iw)
    b = model.bias_forces(kin, _state(model, qd, "qd"), Iw)
    return np.linalg.solve(M, _state(model, tau, "tau") - b)


def convergence_factor(robot, estimate, q_samples) -> float:
    """rho of condition (2.4): max over the given states of ||I - Ahat(q) A(q)^{-1}||_2.

    Args:
      q_samples: (m, n) joint positions at which to evaluate (docs/model.md#7-the-estimate-and-the-convergence-factor-rho takes
        the maximum over [-2 pi, 2 pi]^n; pass a grid or random samples of it).
    """
    true, est = _Model(robot), _Model(estimate)
    share = est.same_kinematics(true)
    rho = 0.0
    eye = np.eye(true.n)
    for q in np.atleast_2d(np.asarray(q_samples, dtype=np.float64)):
        kin = true.kinematics(q)
        A = true.mass_matrix(kin)
        Ahat = est.mass_matrix(kin if share else est.kinematics(q))
        G = eye - np.linalg.solve(A.T, Ahat.T).T  # I - Ahat A^{-1}
        rho = max(rho, float(np.linalg.norm(G, 2)))
    return rho


# ---------------------------------------------------------------------------------
# Reference (3.3) and disturbance (3.7)
# ---------------------------------------------------------------------------------


def reference(t):
    """Desired trajectory of paper eq. (3.3) and its exact derivatives.

    q_d = (4 sin t, 2 cos t, 0.8 cos 2t).

    Args:
      t: scalar or array of times.

    Returns:
      (q_d, q'_d, q''_d), each of shape ``t.shape + (3,)``.
    """
    t = np.asarray(t, dtype=np.float64)
    s, c = np.sin(t), np.cos(t)
    s2, c2 = np.sin(2.0 * t), np.cos(2.0 * t)
    q = np.stack((4.0 * s, 2.0 * c, 0.8 * c2), axis=-1)
    qd = np.stack((4.0 * c, -2.0 * s, -1.6 * s2), axis=-1)
    qdd = np.stack((-4.0 * s, -2.0 * c, -3.2 * c2), axis=-1)
    return q, qd, qdd


# max_t |q_d,i(t)| over [0, 2 pi] (attained at t = pi/2, 0, 0).
_REFERENCE_AMPLITUDE = np.array([4.0, 2.0, 0.8])


def reference_box(eps: float = 0.3):
    """Default CO box (docs/model.md#3-reference-disturbance-and-constraints): Q_max = max_t |q_d,i| + eps, Q_min = -Q_max."""
    q_max = _REFERENCE_AMPLITUDE + eps
    return q_max, -q_max


def disturbance(t):
    """Recurring joint-torque disturbance of paper eq. (3.7).

    eta = (3 t e^{-0.5 t}, 1 - e^{-4t} (1 + 4t), 0.5 (1 - cos 2t)).

    Returns:
      shape ``t.shape + (3,)``.
    """
    t = np.asarray(t, dtype=np.float64)
    return np.stack(
        (
            3.0 * t * np.exp(-0.5 * t),
            1.0 - np.exp(-4.0 * t) * (1.0 + 4.0 * t),
            0.5 * (1.0 - np.cos(2.0 * t)),
        ),
        axis=-1,
    )


def disturbance_derivatives(t) -> tuple:
    """(eta, eta', eta'') of (3.7), differentiated by hand:
    eta_1' = 3 e^{-t/2} (1 - t/2), eta_1'' = e^{-t/2} (0.75 t - 3);
    eta_2' = 16 t e^{-4t}, eta_2'' = 16 e^{-4t} (1 - 4t); eta_3' = sin 2t, eta_3'' = 2 cos 2t."""
    t = np.asarray(t, dtype=np.float64)
    e1, e4 = np.exp(-0.5 * t), np.exp(-4.0 * t)
    d1 = np.stack((3.0 * e1 * (1.0 - 0.5 * t), 16.0 * t * e4, np.sin(2.0 * t)), axis=-1)
    d2 = np.stack((e1 * (0.75 * t - 3.0), 16.0 * e4 * (1.0 - 4.0 * t), 2.0 * np.cos(2.0 * t)), axis=-1)
    return disturbance(t), d1, d2


# The paper's signals under names that trial's and run's ``reference`` / ``disturbance``
# arguments do not shadow.
_paper_reference, _paper_disturbance_derivatives = reference, disturbance_derivatives


def _signal_functions(reference, disturbance, n: int, q_max, q_min) -> tuple:
    """(reference, disturbance derivatives) of a trial: the paper's (3.3), (3.7) by default,
    or the given ones (e.g. jilc.model.references: a reference returns (q_d, q_d', q_d''),
    a disturbance's ``derivatives`` (eta, eta', eta''), on NumPy times)."""
    if reference is None:
        if n != 3:
            raise ValueError(f"robot/estimate: the reference (3.3) is 3-D, got n = {n}")
        ref = _paper_reference
    else:
        ref = reference
        if q_max is None or q_min is None:
            raise ValueError("q_max, q_min: give the CO box with a reference of your own")
    if disturbance is None:
        if n != 3:
            raise ValueError(f"robot/estimate: the disturbance (3.7) is 3-D, got n = {n}")
        dist = _paper_disturbance_derivatives
    else:
        dist = disturbance.derivatives
    return ref, dist


def excursions(res: "TrialResult", eps: float, q_min, q_max) -> dict:
    """The trial's worst excursions outside the eps-hypercylinder and the CO box, from
    its recorded errors and outputs over the measured samples 0..j* (a diverged
    sample is not measured): {region: (largest excess [rad], samples outside, joint)},
    joint -1 and excess 0 if never outside."""
    N = res.e.shape[0] - 1
    last = (res.j_star - 1 if res.diverged else res.j_star) if res.j_star <= N else N
    e, y = res.e[: last + 1], res.y[: last + 1]
    out = {}
    cyl = np.linalg.norm(e, axis=1) - eps
    box_each = np.maximum(y - np.asarray(q_max), np.asarray(q_min) - y)
    for region, excess, joint_of in (("cylinder", cyl, lambda j: int(np.argmax(np.abs(e[j])))),
                                     ("box", box_each.max(axis=1), lambda j: int(np.argmax(box_each[j])))):
        outside = np.flatnonzero(excess >= 0)
        if outside.size == 0:
            out[region] = (0.0, 0, -1)
        else:
            worst = int(outside[np.argmax(excess[outside])])
            out[region] = (float(excess[worst]), int(outside.size), joint_of(worst))
    return out


# ---------------------------------------------------------------------------------
# One trial (docs/model.md#4-one-trial)
# ---------------------------------------------------------------------------------


class TrialResult(NamedTuple):
    """Outcome of one trial (docs/model.md#4-one-trial). N+1 samples t_j = j dt_eff."""

    u_next: np.ndarray  # (N+1, n) u_{k+1} of learning law (3.2); = u_k for j >= j*
    j_star: int  # first violating sample, N+1 if none
    stop_time: float  # t_{j*} if j* <= N else T
    stop_joint: int  # BEA: argmax_i |e_i(t_j*)|; CO: lowest joint out of box; -1
    max_abs_error: np.ndarray  # (n,) max_{j <= j*} |e_i(t_j)|
    error_norm_max: float  # max_{j <= j*} ||e(t_j)||_2
    q: np.ndarray  # (N+1, n) sampled positions, frozen at q[j*] after j*
    qd: np.ndarray  # (N+1, n) sampled velocities, frozen likewise
    e: np.ndarray  # (N+1, n) e_j = q_d(t_j) - q_j for j <= j*, zero after
    converged_trial: bool  # j* == N+1 and max_abs_error < mu for every joint
    diverged: bool  # state non-finite / beyond divergence_guard (see module doc)
    y: np.ndarray  # (N+1, n) measured output (q, or q + disturbance for "output"), frozen like q


def _gain(K, n: int, name: str) -> np.ndarray:
    """Scalar -> K I, (n,) -> diag, (n, n) as is."""
    K = np.asarray(K, dtype=np.float64)
    if K.ndim == 0:
        return K * np.eye(n)
    if K.shape == (n,):
        return np.diag(K)
    if K.shape == (n, n):
        return K
    raise ValueError(f"{name}: expected a scalar, ({n},) or ({n}, {n}), got {K.shape}")


def trial(
    robot,
    estimate,
    Kp,
    Kv,
    Lp,
    Lv,
    u,
    *,
    dt_eff: float,
    N: int,
    substeps: int = 1,
    algorithm: str,
    eps: float = 0.3,
    q_max=None,
    q_min=None,
    disturbance_scale: float = 1.0,
    mu: float = 0.005,
    divergence_guard: float = 1e6,
    placement: str = "torque",
    reference=None,
    disturbance=None,
    torque_limit=None,
    control_period: int = 0,
    input_delay: int = 0,
    velocity_alpha=None,
    torque_rate_limit=None,
) -> TrialResult:
    """One trial of BEA-ILC / CO-ILC / ILC, docs/model.md#4-one-trial taken literally.

    The true plant is ``robot`` (paper eq. 2.1 with the disturbance eta of (3.7),
    scaled by ``disturbance_scale``, added to the joint torque); Ahat is the mass
    matrix of ``estimate``. The trial starts at q(0) = q_d(0), q'(0) = q'_d(0) of
    the reference (3.3).

    Control at any time s in [t_j, t_{j+1}) (every RK4 stage), feedback law (3.1):
        u = u_k(t_j) + Ahat(q) [q''_d(s) + Kv (q'_d(s) - q') + Kp (q_d(s) - q)]
    (the feed-forward is held at u_k(t_j), zero-order hold), and the true dynamics
    is q'' = A(q)^{-1} (u + disturbance_scale eta(s) - n(q, q')).

    For j = 0..N: the sampled state x_j is checked (BEA: ||q_d(t_j) - q_j||_2 >= eps
    violates; CO: some q_i <= q_min_i or q_i >= q_max_i violates; "ilc": never). The
    first violating sample is j*; there the trial stops (nothing more is integrated
    or learned). Otherwise learning law (3.2) updates sample j,
        u_{k+1}(t_j) = u_k(t_j) + Ahat(q_j) [q''_d(t_j) - q''_j
                        + Lv (q'_d(t_j) - q'_j) + Lp (q_d(t_j) - q_j)],
    with q''_j the true acceleration at x_j under the control applied at t_j (that
    is the first RK4 stage of the interval, so it is computed once), and, if j < N,
    the state is integrated to t_{j+1} by ``substeps`` classic RK4 steps of
    h = dt_eff / substeps. For j >= j*, u_{k+1}(t_j) = u_k(t_j).

    Args:
      robot, estimate: :class:`jilc.Robot` (n = 3 with the paper's reference and disturbance).
      Kp, Kv, Lp, Lv: gains, (n, n) matrices (a scalar or (n,) diagonal is accepted).
      u: (N+1, n) feed-forward u_k on the grid t_j = j dt_eff.
      dt_eff, N: the grid (T = N dt_eff).
      substeps: RK4 steps per sample interval.
      algorithm: "bea", "co" or "ilc".
      eps: BEA hypercylinder radius.
      q_max, q_min: (n,) CO box; default :func:`reference_box` (eps).
      disturbance_scale: factor on eta (0 turns it off).
      mu: accuracy goal on max_j |e_i(t_j)|.
      divergence_guard: a sampled |q_i| or |q'_i| above it (or a non-finite state)
        ends the trial as diverged (see the module docstring).
      placement: where the scaled disturbance d = scale eta enters: "torque" (added to
        the joint torque, as above), "acceleration" (added to q'') or "output" (the
        controller, the learning law and the constraints see y = q + d, y' = q' + d',
        y'' = q'' + d'', with d', d'' of :func:`disturbance_derivatives`; Ahat at y).
      reference, disturbance: other signals than (3.3), (3.7) (then any n, and the CO box
        must be given): ``reference(t)`` returns (q_d, q_d', q_d''), ``disturbance.derivatives(t)``
        (eta, eta', eta''), each of shape t.shape + (n,) for NumPy times
        (:mod:`jilc.model.references`).
      torque_limit: (n,) |tau_i| limits on the command u_k(t_j) + u_fb (clipped per
        joint before the disturbance torque is added); None: none.
      control_period: 0 (the continuous feedback above), or a digital controller
        every ``control_period`` samples: at samples j with j % control_period == 0
        the feedback (3.1) is computed at x_j and held (zero-order hold) until the
        next control sample, the torque applied from control sample c on being the
        one computed at control sample c - ``input_delay`` (zero before the first).
      torque_rate_limit: (n,) rate limits r_i [N m / s]: at every stage of the interval
        after sample j > 0 the (clipped) command is clipped to within r_i dt_eff of the
        one applied at sample j - 1; None: none.
      velocity_alpha: None (the feedback of a digital controller reads the exact q'),
        or a in [0, 1): it reads the causal estimate v_c = a v_{c-1} + (1 - a)
        (y_c - y_{c-1}) / (control_period dt_eff), updated at each control sample
        (before the first: v = q'_d(0), y = q(0)).

    Returns:
      :class:`TrialResult`. Sampled states after j* are frozen at the state of
      sample j* (the violating state, which was reached); ``e`` is zero after j*;
      the error maxima run over the measured samples 0..j* (see the module notes).
    """
    algorithm = str(algorithm).lower()
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm: expected one of {ALGORITHMS}, got {algorithm!r}")
    true, est = _Model(robot), _Model(estimate)
    n = true.n
    if est.n != n:
        raise ValueError(f"robot/estimate: {n} and {est.n} joints")
    reference, disturbance_derivatives = _signal_functions(reference, disturbance, n, q_max, q_min)
    N = int(N)
    substeps = int(substeps)
    if N < 1 or substeps < 1:
        raise ValueError(f"N and substeps must be >= 1, got {N}, {substeps}")
    dt_eff = float(dt_eff)
    Kp, Kv = _gain(Kp, n, "Kp"), _gain(Kv, n, "Kv")
    Lp, Lv = _gain(Lp, n, "Lp"), _gain(Lv, n, "Lv")
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (N + 1, n):
        raise ValueError(f"u: expected shape ({N + 1}, {n}), got {u.shape}")
    default_max, default_min = reference_box(eps)
    q_max = default_max if q_max is None else np.asarray(q_max, dtype=np.float64)
    q_min = default_min if q_min is None else np.asarray(q_min, dtype=np.float64)
    share = est.same_kinematics(true)
    T = N * dt_eff
    h = dt_eff / substeps
    ds = float(disturbance_scale)

    # Reference and disturbance at the samples and at every RK4 stage time
    # s = t_j + m h + c h, c in (0, 1/2, 1), m = 0..substeps-1.
    t = np.arange(N + 1) * dt_eff
    qr, qdr, qddr = reference(t)
    stage_t = (
        t[:N, None, None]
        + np.arange(substeps)[None, :, None] * h
        + np.array([0.0, 0.5, 1.0])[None, None, :] * h
    )
    s_q, s_qd, s_qdd = reference(stage_t)  # (N, substeps, 3, n)
    if placement not in ("torque", "acceleration", "output"):
        raise ValueError(f"placement: expected torque, acceleration or output, got {placement!r}")
    s_d = ds * np.stack(disturbance_derivatives(stage_t))  # (3, N, substeps, 3, n): d, d', d''
    d_samples = ds * np.stack(disturbance_derivatives(t))  # (3, N+1, n)
    zero = np.zeros(n)

    def acceleration(uj, q, qd, q_d, qd_d, qdd_d, d):
        """True q'' under feedback (3.1) + feed-forward uj + disturbance d = (d, d', d'');
        also Ahat and the measured (y, y', y'' - q'')."""
        out = placement == "output"
        y, yd = (q + d[0], qd + d[1]) if out else (q, qd)
        kin = true.kinematics(q)
        Iw = true.inertia_world(kin)
        A = true.mass_matrix(kin, Iw)
        b = true.bias_forces(kin, qd, Iw)
        Ahat = est.mass_matrix(est.kinematics(y) if out or not share else kin)
        fb = Ahat @ (qdd_d + Kv @ (qd_d - yd) + Kp @ (q_d - y)) if held is None else held
        cmd = uj + fb if torque_limit is None else np.clip(uj + fb, -limit, limit)
        if rate is not None and band["prev"] is not None:
            cmd = np.clip(cmd, band["prev"] - rate * dt_eff, band["prev"] + rate * dt_eff)
        band["last"] = cmd
        tau = cmd + (d[0] if placement == "torque" else zero)
        qdd = np.linalg.solve(A, tau - b) + (d[0] if placement == "acceleration" else zero)
        return qdd, Ahat, (y, yd, d[2] if out else zero)

    limit = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, np.float64), (n,))
    rate = None if torque_rate_limit is None else np.broadcast_to(np.asarray(torque_rate_limit, np.float64), (n,))
    band = {"prev": None, "last": None}  # the torque applied at the last sample (rate limit); the last command
    held = None  # the digital controller's applied torque (None: continuous feedback)
    queue = [zero] * (int(input_delay) + 1)  # queue[i]: computed i control samples ago
    v_est, y_prev = qdr[0].copy(), qr[0].copy()  # the causal velocity estimate (velocity_alpha)

    Q = np.zeros((N + 1, n))
    QD = np.zeros((N + 1, n))
    E = np.zeros((N + 1, n))
    Y = np.zeros((N + 1, n))
    u_next = u.copy()
    j_star, stop_joint, diverged = N + 1, -1, False
    q, qd = qr[0].copy(), qdr[0].copy()

    with np.errstate(all="ignore"):
        for j in range(N + 1):
            finite = np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
            if not finite:
                diverged, j_star = True, j
                if j > 0:  # freeze at the last finite sample
                    Q[j], QD[j], E[j], Y[j] = Q[j - 1], QD[j - 1], E[j - 1], Y[j - 1]
                break
            Q[j], QD[j] = q, qd
            y = q + d_samples[0, j] if placement == "output" else q
            Y[j] = y
            e = qr[j] - y
            E[j] = e
            # Constraint check on the sampled state x_j (a finite violating state is
            # a cut, whatever its size).
            if algorithm == "bea":
                if np.linalg.norm(e) >= eps:
                    j_star, stop_joint = j, int(np.argmax(np.abs(e)))
                    break
            elif algorithm == "co":
                out = (y <= q_min) | (y >= q_max)
                if np.any(out):
                    j_star, stop_joint = j, int(np.argmax(out))
                    break
            # Divergence guard: a state beyond it that the constraint did not stop.
            if max(np.abs(q).max(), np.abs(qd).max()) > divergence_guard:
                diverged, j_star = True, j
                Q[j], QD[j], E[j], Y[j] = (Q[j - 1], QD[j - 1], E[j - 1], Y[j - 1]) if j > 0 else (Q[j], QD[j], E[j], Y[j])
                break
            # Learning law (3.2) at sample j. The acceleration at x_j under the
            # control applied at t_j is the first RK4 stage of the interval.
            if control_period and j % control_period == 0:  # the controller's sample: compute, hold, delay
                held = None
                kin_j = est.kinematics(y)
                v_fb = qd
                if velocity_alpha is not None:  # the filtered backward difference of the samples
                    v_est = velocity_alpha * v_est + (1.0 - velocity_alpha) * (y - y_prev) / (control_period * dt_eff)
                    y_prev, v_fb = y, v_est
                fb_new = est.mass_matrix(kin_j) @ (qddr[j] + Kv @ (qdr[j] - v_fb) + Kp @ (qr[j] - y))
                queue = [fb_new] + queue[:-1]
                held = queue[-1]
            qdd_j, Ahat, (y, yd, ydd_offset) = acceleration(
                u[j], q, qd, qr[j], qdr[j], qddr[j], d_samples[:, j]
            )
            applied_j = band["last"]
            u_next[j] = u[j] + Ahat @ (
                qddr[j] - (qdd_j + ydd_offset) + Lv @ (qdr[j] - yd) + Lp @ (qr[j] - y)
            )
            if j == N:
                break
            # Integrate to t_{j+1}: `substeps` classic RK4 steps, u held at u[j].
            for m in range(substeps):
                sq, sqd, sqdd, sd = s_q[j, m], s_qd[j, m], s_qdd[j, m], s_d[:, j, m]
                if m == 0:
                    k1v = qdd_j  # same time t_j, same state, same control
                else:
                    k1v = acceleration(u[j], q, qd, sq[0], sqd[0], sqdd[0], sd[:, 0])[0]
                k1q = qd
                q2, qd2 = q + 0.5 * h * k1q, qd + 0.5 * h * k1v
                k2v = acceleration(u[j], q2, qd2, sq[1], sqd[1], sqdd[1], sd[:, 1])[0]
                k2q = qd2
                q3, qd3 = q + 0.5 * h * k2q, qd + 0.5 * h * k2v
                k3v = acceleration(u[j], q3, qd3, sq[1], sqd[1], sqdd[1], sd[:, 1])[0]
                k3q = qd3
                q4, qd4 = q + h * k3q, qd + h * k3v
                k4v = acceleration(u[j], q4, qd4, sq[2], sqd[2], sqdd[2], sd[:, 2])[0]
                k4q = qd4
                q = q + (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
                qd = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            band["prev"] = applied_j

    # Freeze the sampled state after j* (u_next already equals u there).
    if j_star <= N:
        Q[j_star + 1 :] = Q[j_star]
        QD[j_star + 1 :] = QD[j_star]
        Y[j_star + 1 :] = Y[j_star]
    # Error maxima over the measured samples 0..j*: the violating sample was
    # measured (so a cut BEA trial reports ||e|| >= eps, as in the paper's Fig. 3);
    # a diverged sample was not (samples j < j*, sample 0 alone if j* = 0).
    if diverged:
        reached = E[: max(j_star, 1)]
    else:
        reached = E[: min(j_star + 1, N + 1)]
    max_abs_error = np.abs(reached).max(axis=0)
    error_norm_max = float(np.linalg.norm(reached, axis=1).max())
    converged_trial = bool(j_star == N + 1 and np.all(max_abs_error < mu))
    return TrialResult(
        u_next=u_next,
        j_star=int(j_star),
        stop_time=float(t[j_star]) if j_star <= N else float(T),
        stop_joint=int(stop_joint),
        max_abs_error=max_abs_error,
        error_norm_max=error_norm_max,
        q=Q,
        qd=QD,
        e=E,
        converged_trial=converged_trial,
        diverged=bool(diverged),
        y=Y,
    )


# ---------------------------------------------------------------------------------
# A learning run
# ---------------------------------------------------------------------------------


def run(
    robot,
    estimate,
    Kp,
    Kv,
    Lp,
    Lv,
    *,
    T: float = 2.0 * math.pi,
    dt: float = 1e-3,
    substeps: int = 1,
    algorithm: str,
    eps: float = 0.3,
    mu: float = 0.005,
    q_max=None,
    q_min=None,
    max_iterations: int = 100,
    disturbance_scale: float = 1.0,
    divergence_guard: float = 1e6,
    keep_trials: bool = True,
    placement: str = "torque",
    reference=None,
    disturbance=None,
    torque_limit=None,
    control_period: int = 0,
    input_delay: int = 0,
    velocity_alpha=None,
    torque_rate_limit=None,
) -> dict:
    """A whole learning run: trials k = 0, 1, ... with u_0 = 0 (docs/model.md#4-one-trial).

    Grid N = round(T / dt), dt_eff = T / N. Each trial is :func:`trial` (feedback
    law 3.1, learning law 3.2, reference 3.3, disturbance 3.7); u_{k+1} = the
    trial's ``u_next``. The run stops at the first trial k that meets the goal
    (j* = N+1 and max_j |e_i(t_j)| < mu for every i): ``iterations = k``,
    ``converged = True``. It also stops, not converged, after ``max_iterations``
    trials or at a diverged trial (``iterations = None``).

    Returns:
      dict with ``iterations`` (int or None), ``converged`` (bool), ``diverged``
      (bool), ``trials_run`` (int), ``N``, ``dt_eff``, ``q_max``, ``q_min``,
      per-trial lists/arrays ``j_star`` (K,), ``stop_time`` (K,), ``stop_joint``
      (K,), ``max_abs_error`` (K, n), ``error_norm_max`` (K,), ``cut`` (K,) bool,
      ``u_last`` (the feed-forward of the last trial, (N+1, n)) and, if
      ``keep_trials``, ``trials`` (list of :class:`TrialResult`).
    """
    N = int(round(T / dt))
    if N < 1:
        raise ValueError(f"T / dt must round to >= 1 sample, got T={T}, dt={dt}")
    dt_eff = T / N
    n = int(np.shape(robot.masses)[-1])
    _signal_functions(reference, disturbance, n, q_max, q_min)  # a custom reference needs its box
    default_max, default_min = reference_box(eps)
    q_max = default_max if q_max is None else np.asarray(q_max, dtype=np.float64)
    q_min = default_min if q_min is None else np.asarray(q_min, dtype=np.float64)
    u = np.zeros((N + 1, n))
    results = []
    iterations, converged, diverged = None, False, False
    for k in range(int(max_iterations)):
        res = trial(
            robot, estimate, Kp, Kv, Lp, Lv, u,
            dt_eff=dt_eff, N=N, substeps=substeps, algorithm=algorithm, eps=eps,
            q_max=q_max, q_min=q_min, disturbance_scale=disturbance_scale, mu=mu,
            divergence_guard=divergence_guard, placement=placement,
            reference=reference, disturbance=disturbance,
            torque_limit=torque_limit, control_period=control_period, input_delay=input_delay,
            velocity_alpha=velocity_alpha, torque_rate_limit=torque_rate_limit,
        )  # fmt: skip
        results.append(res)
        u_last = u
        if res.converged_trial:
            iterations, converged = k, True
            break
        if res.diverged:
            diverged = True
            break
        u = res.u_next
    out = {
        "iterations": iterations,
        "converged": converged,
        "diverged": diverged,
        "trials_run": len(results),
        "N": N,
        "dt_eff": dt_eff,
        "q_max": q_max,
        "q_min": q_min,
        "j_star": np.array([r.j_star for r in results]),
        "stop_time": np.array([r.stop_time for r in results]),
        "stop_joint": np.array([r.stop_joint for r in results]),
        "max_abs_error": np.stack([r.max_abs_error for r in results]),
        "error_norm_max": np.array([r.error_norm_max for r in results]),
        "cut": np.array([r.j_star <= N for r in results]),
        "u_last": u_last,
    }
    if keep_trials:
        out["trials"] = results
    return out
