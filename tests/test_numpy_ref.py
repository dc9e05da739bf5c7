"""Tests of the plain-NumPy reference (jilc.bench.numpy_ref): dynamics against Pinocchio,
reference (3.3) / disturbance (3.7), the stop rules of docs/model.md section 3, and short
learning runs with gain set 1 (3.8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jilc
from jilc.bench import numpy_ref as nr
from tests.helpers import pinocchio_model, random_robot

pin = pytest.importorskip("pinocchio")

I3 = np.eye(3)
GAINS_1 = dict(Kp=120 * I3, Kv=60 * I3, Lp=100 * I3, Lv=20 * I3)  # paper (3.8)
# A fixed imperfect estimate (all masses, hence inertias, 20 % low), so that the
# tests do not depend on the default of jilc.paper_estimate().
ESTIMATE = jilc.paper_robot(masses=(0.12, 0.4, 0.28))


# ---------------------------------------------------------------------------------
# Dynamics vs Pinocchio
# ---------------------------------------------------------------------------------

# Gravity off the world z axis: a wrong gravity direction cannot hide behind the
# paper's convention.
TILTED_GRAVITY = (0.4, -1.1, -9.81)

ROBOTS = {
    "paper": jilc.paper_robot(),
    "paper_friction": jilc.paper_robot(viscous=(0.2, 0.3, 0.1), coulomb=(0.05, 0.1, 0.2)),
    "random4": random_robot(7, 4, gravity=TILTED_GRAVITY),
}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_dynamics_match_pinocchio(name):
    robot = ROBOTS[name]
    n = len(robot.masses)
    model = pinocchio_model(robot)
    data = model.createData()
    rng = np.random.default_rng(123)
    for _ in range(50):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, size=n)
        qd = rng.uniform(-3.0, 3.0, size=n)
        tau = rng.uniform(-5.0, 5.0, size=n)
        friction = robot.viscous * qd + robot.coulomb * np.sign(qd)

        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        b_pin = pin.rnea(model, data, q, qd, np.zeros(n)) + friction
        qdd_pin = pin.aba(model, data, q, qd, tau - friction)

        M = nr.mass_matrix(robot, q)
        np.testing.assert_allclose(M, M_pin, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=0)
        np.testing.assert_allclose(
            nr.bias_forces(robot, q, qd), b_pin, rtol=1e-10, atol=1e-12
        )
        np.testing.assert_allclose(
            nr.forward_dynamics(robot, q, qd, tau), qdd_pin, rtol=1e-10, atol=1e-10
        )


def test_friction_enters_bias_forces():
    base = ROBOTS["paper"]
    rough = ROBOTS["paper_friction"]
    q, qd = np.array([0.3, -0.7, 1.1]), np.array([0.5, -2.0, 0.8])
    diff = nr.bias_forces(rough, q, qd) - nr.bias_forces(base, q, qd)
    np.testing.assert_allclose(diff, rough.viscous * qd + rough.coulomb * np.sign(qd))


def test_convergence_factor_zero_for_exact_estimate():
    robot = jilc.paper_robot()
    qs = np.random.default_rng(0).uniform(-2 * np.pi, 2 * np.pi, size=(20, 3))
    assert nr.convergence_factor(robot, robot, qs) == pytest.approx(0.0, abs=1e-12)
    # Uniformly 20 % lighter estimate: Ahat = 0.8 A, so I - Ahat A^-1 = 0.2 I.
    assert nr.convergence_factor(robot, ESTIMATE, qs) == pytest.approx(0.2, rel=1e-9)


# ---------------------------------------------------------------------------------
# Reference (3.3) and disturbance (3.7)
# ---------------------------------------------------------------------------------


def test_reference_values_and_derivatives():
    t = np.linspace(0.0, 2 * np.pi, 37)
    q, qd, qdd = nr.reference(t)
    assert q.shape == qd.shape == qdd.shape == (37, 3)
    np.testing.assert_allclose(
        q, np.stack([4 * np.sin(t), 2 * np.cos(t), 0.8 * np.cos(2 * t)], -1), atol=1e-15
    )
    h = 1e-5
    qp, qdp, _ = nr.reference(t + h)
    qm, qdm, _ = nr.reference(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, rtol=0, atol=1e-8)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, rtol=0, atol=1e-8)
    # Scalar time.
    q0, qd0, qdd0 = nr.reference(0.0)
    np.testing.assert_allclose(q0, [0.0, 2.0, 0.8])
    np.testing.assert_allclose(qd0, [4.0, 0.0, 0.0])
    np.testing.assert_allclose(qdd0, [0.0, -2.0, -3.2])


def test_disturbance_values():
    np.testing.assert_allclose(nr.disturbance(0.0), [0.0, 0.0, 0.0], atol=0)
    np.testing.assert_allclose(
        nr.disturbance(1.0),
        [3 * math.exp(-0.5), 1 - 5 * math.exp(-4.0), 0.5 * (1 - math.cos(2.0))],
        rtol=1e-15,
    )
    t = np.linspace(0.0, 2 * np.pi, 11)
    eta = nr.disturbance(t)
    assert eta.shape == (11, 3)
    # Finite-difference check of the closed-form slopes of each component.
    h = 1e-6
    slope = (nr.disturbance(t + h) - nr.disturbance(t - h)) / (2 * h)
    exact = np.stack(
        [
            3 * np.exp(-0.5 * t) * (1 - 0.5 * t),
            16 * t * np.exp(-4 * t),
            np.sin(2 * t),
        ],
        -1,
    )
    np.testing.assert_allclose(slope[1:], exact[1:], atol=1e-8)


def test_reference_box_default():
    q_max, q_min = nr.reference_box()
    np.testing.assert_allclose(q_max, [4.3, 2.3, 1.1])
    np.testing.assert_allclose(q_min, [-4.3, -2.3, -1.1])


# ---------------------------------------------------------------------------------
# One trial: stop rule, learning law, freezing
# ---------------------------------------------------------------------------------

N = 628
DT = 2 * np.pi / N
ROBOT = jilc.paper_robot()


def _trial(u, algorithm, **kw):
    return nr.trial(ROBOT, ESTIMATE, u=u, dt_eff=DT, N=N, algorithm=algorithm, **GAINS_1, **kw)


@pytest.fixture(scope="module")
def zero_trials():
    u = np.zeros((N + 1, 3))
    return {alg: _trial(u, alg) for alg in ("bea", "co", "ilc")}


def _push(j0, joint, value):
    u = np.zeros((N + 1, 3))
    u[j0:, joint] = value
    return u


@pytest.mark.parametrize("algorithm", ["bea", "co"])
def test_stop_rule_huge_feedforward(algorithm, zero_trials):
    # A feed-forward torque of 1e3 N m on joint 3 from sample j0 on: u[j0] acts on
    # [t_j0, t_j0+1) (zero-order hold), so x_j0 is untouched and x_j0+1 violates.
    j0 = 50
    u = _push(j0, 2, 1e3)
    res = _trial(u, algorithm)
    base = zero_trials[algorithm]
    assert base.j_star > j0 + 1  # the unpushed trial survives past j0 + 1
    assert res.j_star == j0 + 1
    assert res.stop_time == pytest.approx((j0 + 1) * DT, rel=1e-14)
    assert res.stop_joint == 2
    # Causality: samples up to j0 are the same as without the push.
    np.testing.assert_array_equal(res.q[: j0 + 1], base.q[: j0 + 1])
    # No learning at or after j*; learning before it (same as the unpushed trial,
    # except at j0, where the feed-forward differs).
    np.testing.assert_array_equal(res.u_next[res.j_star :], u[res.j_star :])
    np.testing.assert_array_equal(res.u_next[:j0], base.u_next[:j0])
    assert np.all(np.any(res.u_next[1 : res.j_star] != u[1 : res.j_star], axis=1))
    # Frozen state after j*.
    np.testing.assert_array_equal(res.q[res.j_star :], np.broadcast_to(res.q[res.j_star], res.q[res.j_star :].shape))
    # Error maxima over the measured samples 0..j* (the violating one included).
    e = nr.reference(np.arange(N + 1) * DT)[0] - res.q
    np.testing.assert_allclose(res.max_abs_error, np.abs(e[: res.j_star + 1]).max(axis=0))
    assert res.error_norm_max == pytest.approx(np.linalg.norm(e[: res.j_star + 1], axis=1).max())
    assert not res.converged_trial and not res.diverged
    # The stop cause is consistent with the definition at j*.
    q_star = res.q[res.j_star]
    if algorithm == "bea":
        assert np.linalg.norm(e[res.j_star]) >= 0.3
        assert res.stop_joint == int(np.argmax(np.abs(e[res.j_star])))
    else:
        assert q_star[2] >= 1.1
        assert np.all(np.abs(q_star[:2]) < [4.3, 2.3])


def test_stop_rule_co_lowest_joint_at_sample_zero():
    # q(0) = q_d(0) = (0, 2, 0.8): with these bounds joints 2 and 3 are both out.
    u = np.random.default_rng(1).normal(size=(N + 1, 3))
    res = _trial(u, "co", q_max=[10.0, 10.0, 10.0], q_min=[-10.0, 2.5, 0.9])
    assert res.j_star == 0
    assert res.stop_joint == 1
    assert res.stop_time == 0.0
    np.testing.assert_array_equal(res.u_next, u)
    np.testing.assert_array_equal(res.q, np.broadcast_to([0.0, 2.0, 0.8], (N + 1, 3)))
    np.testing.assert_array_equal(res.max_abs_error, [0.0, 0.0, 0.0])


def test_stop_rule_co_boundary_is_violation():
    # q_i >= q_max_i violates (closed bound): q_2(0) = 2 exactly.
    res = _trial(np.zeros((N + 1, 3)), "co", q_max=[10.0, 2.0, 10.0], q_min=[-10.0] * 3)
    assert (res.j_star, res.stop_joint) == (0, 1)


def test_bea_tiny_eps_and_learning_law_at_sample_zero():
    u = np.random.default_rng(2).normal(size=(N + 1, 3))
    # e(t_0) = 0 exactly, so eps = 0 stops at sample 0 (||e|| >= eps) ...
    res0 = _trial(u, "bea", eps=0.0)
    assert res0.j_star == 0
    np.testing.assert_array_equal(res0.u_next, u)
    # ... and a tiny eps > 0 at sample 1, after exactly one learning update.
    res = _trial(u, "bea", eps=1e-12)
    assert res.j_star == 1
    np.testing.assert_array_equal(res.u_next[1:], u[1:])
    # Learning law (3.2) at t_0 by hand: e = e' = 0 there.
    q_d, qd_d, qdd_d = nr.reference(0.0)
    Ahat = nr.mass_matrix(ESTIMATE, q_d)
    tau = u[0] + Ahat @ qdd_d + nr.disturbance(0.0)  # feedback (3.1) + eta
    qdd0 = nr.forward_dynamics(ROBOT, q_d, qd_d, tau)
    np.testing.assert_allclose(res.u_next[0], u[0] + Ahat @ (qdd_d - qdd0), rtol=1e-13, atol=1e-13)


def test_learning_law_at_sample_one_by_hand(zero_trials):
    res = zero_trials["ilc"]
    j = 1
    t = j * DT
    q, qd = res.q[j], res.qd[j]
    q_d, qd_d, qdd_d = nr.reference(t)
    Ahat = nr.mass_matrix(ESTIMATE, q)
    Kp, Kv, Lp, Lv = (GAINS_1[k] for k in ("Kp", "Kv", "Lp", "Lv"))
    tau = Ahat @ (qdd_d + Kv @ (qd_d - qd) + Kp @ (q_d - q)) + nr.disturbance(t)
    qdd = nr.forward_dynamics(ROBOT, q, qd, tau)
    expected = Ahat @ (qdd_d - qdd + Lv @ (qd_d - qd) + Lp @ (q_d - q))
    np.testing.assert_allclose(res.u_next[j], expected, rtol=1e-12, atol=1e-14)


def test_rk4_fourth_order():
    # Halving the RK4 step divides the trajectory error by ~2^4 = 16 (reference:
    # 8 substeps per sample), so the integrator is classic RK4 with the stage times
    # and the zero-order hold as specified.
    n_short = 100
    u = np.random.default_rng(3).normal(size=(n_short + 1, 3))  # ZOH of u matters
    q = {
        s: nr.trial(ROBOT, ESTIMATE, u=u, dt_eff=DT, N=n_short, algorithm="ilc",
                    substeps=s, **GAINS_1).q
        for s in (1, 2, 8)
    }  # fmt: skip
    d1 = np.abs(q[1] - q[8]).max()
    d2 = np.abs(q[2] - q[8]).max()
    assert 0 < d1 < 1e-4
    assert 12 < d1 / d2 < 24  # 19.5 here: not yet fully asymptotic


def test_ilc_never_cut_and_diverged_guard(zero_trials):
    res = zero_trials["ilc"]
    assert res.j_star == N + 1 and res.stop_joint == -1 and not res.diverged
    assert res.stop_time == pytest.approx(2 * np.pi)
    assert zero_trials["bea"].j_star <= N  # the same trial is cut under BEA
    # A tiny divergence guard flags the pushed ILC trial as diverged, finite numbers.
    out = _trial(_push(10, 2, 1e3), "ilc", divergence_guard=50.0)
    assert out.diverged and out.j_star <= N
    assert np.all(np.isfinite(out.q)) and np.all(np.isfinite(out.u_next))
    np.testing.assert_array_equal(out.u_next[out.j_star :], _push(10, 2, 1e3)[out.j_star :])


def test_trial_rejects_bad_input():
    with pytest.raises(ValueError, match="algorithm"):
        _trial(np.zeros((N + 1, 3)), "pid")
    with pytest.raises(ValueError, match="u"):
        _trial(np.zeros((N, 3)), "bea")


# ---------------------------------------------------------------------------------
# Short learning runs, gain set 1 (3.8), dt = 1e-2
# ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_run_co_error_decreases():
    out = nr.run(ROBOT, ESTIMATE, **GAINS_1, dt=1e-2, algorithm="co", max_iterations=12)
    assert out["N"] == 628 and out["trials_run"] == 12 and not out["converged"]
    assert out["iterations"] is None
    full = np.flatnonzero(~out["cut"])
    assert full.size >= 5
    # Once the trials run to T, the error norm decreases trial after trial ...
    err = out["error_norm_max"][full[0] :]
    assert np.all(~out["cut"][full[0] :])
    assert np.all(np.diff(err) < 0)
    assert err[-1] < 0.2 * err[0]
    # ... and every joint's max error ends well below where it started.
    assert np.all(out["max_abs_error"][-1] < out["max_abs_error"][full[0]])
    # Cut trials stop on a joint out of the box, at increasing times.
    cut = np.flatnonzero(out["cut"])
    assert np.all(out["stop_joint"][cut] >= 0)
    assert np.all(np.diff(out["j_star"][cut]) > 0)


@pytest.mark.slow
def test_run_bea_stop_time_then_error_decrease():
    out = nr.run(ROBOT, ESTIMATE, **GAINS_1, dt=1e-2, algorithm="bea", max_iterations=40)
    cut = out["cut"]
    # Learning pushes the stop time out ...
    assert cut[0]
    assert out["j_star"][-1] == out["N"] + 1
    # ... every cut trial reaches the hypercylinder's wall at j* (at dt = 1e-2 the
    # sampled error can overshoot eps by a few hundredths) ...
    assert np.all(out["error_norm_max"][cut] >= 0.3)
    assert np.all(out["error_norm_max"][cut] < 0.45)
    # ... and once trials run to T, the max error decreases.
    first_full = int(np.flatnonzero(~cut)[0])
    assert np.all(~cut[first_full:])
    err = out["error_norm_max"][first_full:]
    assert err.size >= 4
    assert np.all(np.diff(err[:4]) < 0)
    assert err[-1] < 0.2 * err[0]
