"""The closed loop (2.1) + (3.1): one evaluation at an RK4 stage, and the RK4 steps of a sample.

:func:`stage` composes the trial's components at one stage time: the sensor's
measured output (what the controller sees), the plant's true inertia and bias
forces, the estimate's inertia Ahat(y), the feedback (3.1), the disturbance where
it enters, and the true acceleration

    q'' = A(q)^-1 [u_k(t_j) + u_fb - c(q, q') - g(q) - friction (+ eta as a torque)]

(+ eta as an acceleration). :func:`advance` integrates ``substeps`` RK4 steps of it
from one sample to the next with u_k(t_j) held (ZOH), through the one RK4 of
:mod:`jilc.engine.integrate`. The engine's trial, the tuner's surrogate and the
identification's re-simulation all evaluate the closed loop here.

Every per-run value is a (B,) array (a joint's entry over the batch), so each
evaluation is elementwise arithmetic that XLA fuses into one loop. XLA's CPU
backend has no multi-output loop fusion, so a stage ends in ``la.tie``: one fusion
that computes everything the stage emits once (each tie is an identity).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..model import _linalg as la
from ..model import closed_form as cf
from ..model import dynamics as dyn
from .components import actuator as actuator_
from .components import plant as plant_
from .components.plant import ACCELERATION, TORQUE
from .components.sensor import measure, read
from .integrate import RK4_NODES, rk4_scan, rk4_stages
from .signals import signals, stage_signals
from .thresholds import UNROLL_SUBSTEPS

__all__ = ["Stage", "Models", "models", "stage", "rk4_substep", "advance"]


class Models(NamedTuple):
    """The robot and the estimate a trial computes with."""

    robot: object  # Robot: folded constants, and per-run fields of shape (B, ...) for model variants
    estimate: object  # Robot: the controller's model (Ahat of (3.1) and L of (3.2))


def models(st, p) -> Models:
    """The models of the batch: the fields all runs share are constants that fold into
    the code, the per-run ones come from ``p`` (batch axis moved back in front)."""
    def resolve(frozen, leaves):
        robot = frozen.robot
        return robot._replace(**{f: jnp.moveaxis(v, -1, 0) for f, v in leaves.items()}) if leaves else robot

    return Models(resolve(st.plant.robot, p.plant.robot), resolve(st.estimate, p.estimate))


class Stage(NamedTuple):
    """One evaluation of the closed loop at a stage (see :func:`stage`)."""

    qdd: list  # n x (B,) true acceleration
    Ahat: list | None  # n x n x (B,) estimated inertia matrix (when asked for)
    e: list  # n x (B,) q_d - y (y: the measured output)
    ed: list  # n x (B,) q'_d - y'
    qdd_d: list  # n x (B,) q''_d
    eta: list  # n x (B,) the scaled disturbance
    extra: object  # the caller's values materialised with the stage
    ydd: list  # n x (B,) measured acceleration y'' (the learning update's q''_j)
    ahead: list | None  # n x (B,) q' + a q'' (the next RK4 stage's velocity, when asked for)
    fb: list  # n x (B,) the feedback torque (3.1) (what a recording reads; otherwise unused)
    saturated: object = None  # (B,) bool: some joint's command beyond its limit (a saturating actuator)
    held: object = None  # a digital controller's torque slots after this stage's control sample
    tau: object = None  # n x (B,) the applied joint torque (a rate-limited actuator's next band centre)


def _inertias(st, m: Models, q, qd, y, trig, trig_hat) -> tuple:
    """(A(q), Ahat(y), bias forces, friction): the plant's and the estimate's, from one
    set of kinematics where robot and estimate share them. A plant that computes q''
    itself (``st.plant.direct``) gives none of its own: (None, Ahat(y), None, None)."""
    if st.plant.direct:
        if st.plant.closed_form:  # the estimate's structure
            return None, cf.mass_matrix_entries(cf.arm_terms(cf.constants(m.estimate), trig_hat[1], trig_hat[2])), \
                None, None
        return None, dyn.mass_matrix_entries(m.estimate, dyn.chain_kinematics(m.estimate, y, trig_hat)), None, None
    if st.plant.closed_form:  # the paper arm's structure (model/closed_form.py)
        A, bias, fric = plant_.forces(st.plant, m.robot, q, qd, trig)
        Ahat = cf.mass_matrix_entries(cf.arm_terms(cf.constants(m.estimate), trig_hat[1], trig_hat[2]))
        return A, Ahat, bias, fric
    chain = dyn.chain_kinematics(m.robot, q, trig)
    chain_hat = chain if (y is q and st.shared_kinematics) else dyn.chain_kinematics(m.estimate, y, trig_hat)
    A, bias, fric = plant_.forces(st.plant, m.robot, q, qd, trig, chain)
    return A, dyn.mass_matrix_entries(m.estimate, chain_hat), bias, fric


def stage(st, p, m: Models, u_j, sig, q, qd, keep_Ahat=False, eta=None, extra=None, ahead=None, w=None,
          hold=None, fb_fixed=None, yd_fb=None, rate=None) -> Stage:
    """The closed loop at one stage: true q'' under u_k(t_j) + feedback (3.1) + disturbance
    (3.7); also Ahat(y).

    Args:
      st, p: the batch's static part and per-run parameters (:mod:`jilc.engine.batch`).
      m: :func:`models`.
      u_j: n x (B,) the feed-forward held over the sample.
      sig: the time signals at the stage time (:func:`jilc.engine.signals.signals`).
      q, qd: n x (B,) the state.
      keep_Ahat: return Ahat(y) (the learning law's L).
      eta: the scaled disturbance of this time from an earlier stage (a value with two
        users would be a kernel of its own); default computed here.
      extra: values of the caller's materialised with the stage's fusion.
      ahead: a step a for which the stage also returns q' + a q'' (the next RK4 stage's
        velocity; n <= 3, else None).
      w: the sample's draws (:class:`jilc.engine.components.randomness.SampleDraw`),
        held over the sample interval: the sensor's noise, the noise torque; None: none.
      hold: a digital controller's ``fb_new -> (applied, slots)`` at a sample (the
        torque computed there enters its slots; the applied one drives the plant).
      fb_fixed: the held feedback torque of a digital controller (then (3.1) is not
        evaluated at this stage).
      yd_fb: the velocity the feedback reads instead of y' (a digital controller's estimate).
      rate: a rate-limited actuator's (torque applied at the previous sample, (B,) runs
        at sample 0) (:func:`jilc.engine.components.actuator.command`); None: no band.

    Returns:
      :class:`Stage`. With ``st.tie`` the stage is one multi-output fusion: kinematics,
      A(q), Ahat(y), the bias forces, the control and Cramer's rule are computed once,
      and only what it returns is materialised (q'' by one division per joint, each
      with a single user: XLA's CPU backend keeps a division with several users out of
      its consumers' fusions).
    """
    n, d = st.n, p.plant.disturbance
    q_d, qd_d, qdd_d, eta_t = sig[:4]
    if eta is None:
        eta = plant_.scaled_disturbance(d, eta_t)
    y, yd, ydd_offset = measure(st.plant, d, sig, q, qd)  # the controller sees the measured output only
    if w is not None:  # an encoder's reading of y (noise held over the sample, quantised)
        y = read(st.sensor, p.sensor, y, w.noise)
    trig = [la.sincos(qi) for qi in q]
    trig_hat = trig if y is q else [la.sincos(yi) for yi in y]
    A, Ahat, bias, fric = _inertias(st, m, q, qd, y, trig, trig_hat)
    e = [q_d[i] - y[i] for i in range(n)]
    ed = [qd_d[i] - yd[i] for i in range(n)]
    ed_fb = ed if yd_fb is None else [qd_d[i] - yd_fb[i] for i in range(n)]
    fb = st.feedback.torque(p.feedback, Ahat, e, ed_fb, qdd_d) if fb_fixed is None else list(fb_fixed)  # (3.1)
    held = None
    if hold is not None:  # a digital controller's sample: computed, held, delayed
        fb, held = hold(fb)
    torque = plant_.placed(st.plant, d, TORQUE, eta)
    if w is not None and w.torque is not None:  # the trial's noise torque, after the actuator
        torque = w.torque if torque is None else [torque[i] + w.torque[i] for i in range(n)]
    tau, saturated = actuator_.command(st.actuator, p.actuator, u_j, fb, *(rate or ()))  # u_k(t_j) + u_fb
    applied = tau if rate is not None and st.actuator.rate else None
    if st.plant.direct:  # the plant's own q'' of (2.1) (e.g. MJX: components/mjx_plant.py)
        return _direct(st, d, q, qd, tau, torque, Ahat if keep_Ahat else None, e, ed, qdd_d, eta, extra, ahead,
                       fb, saturated, held, ydd_offset, applied)
    if torque is None:
        rhs = [tau[i] - bias[i] - fric[i] for i in range(n)]  # (2.1)
    else:
        rhs = [tau[i] + torque[i] - bias[i] - fric[i] for i in range(n)]
    Ahat_low = la.lower(Ahat) if keep_Ahat else None

    def accelerate(qdd, eta, scale=1.0):  # torque A(q) eta: q'' gains eta itself
        acceleration = plant_.placed(st.plant, d, ACCELERATION, eta)
        return qdd if acceleration is None else [qdd[i] + scale * acceleration[i] for i in range(n)]

    if not st.tie:
        qdd = accelerate(la.spd_solve(A, rhs), eta)
        v_ahead = None if ahead is None else [qd[i] + ahead * qdd[i] for i in range(n)]
    elif n <= 3:  # the fusion ends at q'' = adj(A) rhs / det A (Cramer)
        num, det = la.adjugate_parts(A, rhs)
        qdd = accelerate([x / det for x in num], eta)
        # q' + a q'' divides again: a division with two users would leave the fusion
        v_ahead = None if ahead is None else [
            qd[i] + x for i, x in enumerate(accelerate([(ahead * x) / det for x in num], eta, ahead))]
        qdd, v_ahead, Ahat_low, eta, extra, saturated = la.tie((qdd, v_ahead, Ahat_low, eta, extra, saturated))
        if hold is None or not st.actuator.limits:
            held, applied = la.tie((held, applied))
        else:  # a digital controller's torque held over the sample, read by the later stages
            # (their fusions would compute (3.1) again for the saturation of u_j + fb)
            held, applied, fb = la.tie((held, applied, fb))
    else:  # Cholesky: n square roots and divisions, each materialised by a tie
        A_low, rhs, Ahat_low, eta, extra, saturated, held, applied = la.tie(
            (la.lower(A), rhs, Ahat_low, eta, extra, saturated, held, applied))
        qdd, v_ahead = la.tie(accelerate(la.spd_solve(la.symmetric(A_low), rhs), eta)), None
    Ahat = la.symmetric(Ahat_low) if keep_Ahat else None
    ydd = qdd if ydd_offset is None else [qdd[i] + ydd_offset[i] for i in range(n)]
    return Stage(qdd, Ahat, e, ed, qdd_d, eta, extra, ydd, v_ahead, fb, saturated, held, applied)


def _direct(st, d, q, qd, tau, torque, Ahat, e, ed, qdd_d, eta, extra, ahead, fb, saturated, held,
            ydd_offset, applied=None) -> Stage:
    """:func:`stage`'s end for a plant that computes q'' itself: the torque disturbance
    added to the joint torque, the acceleration one to its q'' (no tie: the plant's
    program is its own)."""
    n = st.n
    if torque is not None:
        tau = [tau[i] + torque[i] for i in range(n)]
    qdd = st.plant.accelerations(q, qd, tau)
    acceleration = plant_.placed(st.plant, d, ACCELERATION, eta)
    if acceleration is not None:
        qdd = [qdd[i] + acceleration[i] for i in range(n)]
    v_ahead = None if ahead is None else [qd[i] + ahead * qdd[i] for i in range(n)]
    ydd = qdd if ydd_offset is None else [qdd[i] + ydd_offset[i] for i in range(n)]
    return Stage(qdd, Ahat, e, ed, qdd_d, eta, extra, ydd, v_ahead, fb, saturated, held, applied)


def rk4_substep(st, p, m: Models, u_j, sig, q, qd, qdd=None, qd2=None, w=None, fb=None, rate=None):
    """One RK4 step of h = dt / substeps of the closed loop with u_k(t_j) held.

    ``sig`` are the signals at the step's start, middle and end; ``qdd`` the first
    stage's q'' when already known, and ``qd2`` = q' + h/2 q'' with it (the second
    stage's velocity, materialised by the first stage). Stage 3 is at the time of
    stage 2 and takes its scaled disturbance (a value with two users would be a
    kernel of its own).
    """
    which = (0, 1, 1, 2)  # the signal of each stage time (RK4 nodes 0, 1/2, 1/2, 1)

    def field(i, y, eta):
        out = stage(st, p, m, u_j, sig[which[i]], list(y[0]), list(y[1]), eta=eta if i == 2 else None, w=w,
                    fb_fixed=fb, rate=rate)
        return (y[1], out.qdd), out.eta

    h = st.dt_eff / st.substeps
    k1 = None if qdd is None else (list(qd), qdd)
    y2 = None if qd2 is None else ([q[i] + (0.5 * h) * qd[i] for i in range(st.n)], qd2)
    q, qd = rk4_stages(field, (list(q), list(qd)), h, k1=k1, y2=y2)
    return list(q), list(qd)


def advance(st, p, m: Models, u_j, sig, q, qd, qdd, t, qd2=None, w=None, fb=None, rate=None):
    """``substeps`` RK4 steps from t_j = ``t`` (ZOH of u_k(t_j)) to t_{j+1}; ``qdd`` = q''_j
    and ``qd2`` = q'_j + h/2 q''_j (h = dt / substeps) when the caller has them.

    ``sig[m]`` are the signals at t_j + m h / 2 for the substeps written out: all of
    them up to UNROLL_SUBSTEPS substeps, else the first; the others run in a
    ``fori_loop`` (compile time independent of their number) with their own signals.
    A plant that computes q'' itself (``st.plant.direct``) takes :func:`_advance_scanned`.
    """
    if st.plant.direct:
        return _advance_scanned(st, p, m, u_j, q, qd, t, w=w, fb=fb, rate=rate)
    if st.substeps <= UNROLL_SUBSTEPS:
        for s in range(st.substeps):
            q, qd = rk4_substep(st, p, m, u_j, sig[2 * s: 2 * s + 3], q, qd, *((qdd, qd2) if s == 0 else (None, None)),
                                w=w, fb=fb, rate=rate)
        return q, qd
    q, qd = rk4_substep(st, p, m, u_j, sig[:3], q, qd, qdd, qd2, w=w, fb=fb, rate=rate)
    h = st.dt_eff / st.substeps

    def substep(s, state):
        sig_s = stage_signals(st, t + s.astype(st.dtype) * h, 1)
        q_s, qd_s = rk4_substep(st, p, m, u_j, sig_s, state[0], state[1], w=w, fb=fb, rate=rate)
        return tuple(q_s), tuple(qd_s)

    q, qd = jax.lax.fori_loop(1, st.substeps, substep, (tuple(q), tuple(qd)))
    return list(q), list(qd)


def _advance_scanned(st, p, m: Models, u_j, q, qd, t, w=None, fb=None, rate=None):
    """:func:`advance` for a plant that computes q'' itself: the substeps' RK4 stages in
    one ``lax.scan`` (:func:`jilc.engine.integrate.rk4_scan`), so that the plant's
    program (MJX's forward dynamics, large) is traced and compiled once, not once per
    stage; each stage's signals at its own time."""
    h = st.dt_eff / st.substeps
    nodes = jnp.asarray(RK4_NODES, st.dtype)

    def field(r, y, aux):
        t_r = t + ((r // 4).astype(st.dtype) + nodes[r % 4]) * h
        out = stage(st, p, m, u_j, signals(st, t_r), list(y[0]), list(y[1]), w=w, fb_fixed=fb, rate=rate)
        return (y[1], tuple(out.qdd)), aux

    (q, qd), _ = rk4_scan(field, (tuple(q), tuple(qd)), h, st.substeps)
    return list(q), list(qd)
