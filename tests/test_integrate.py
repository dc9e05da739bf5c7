"""RK4: measured convergence order and agreement with a high-order reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jilc
from jilc.engine.integrate import rk4_integrate, rk4_step
from jilc.model.paper_signals import desired, disturbance

ORDER_TOL = 0.2
DOP853_RTOL = 1e-12


def test_measured_order_is_four_on_exact_solution():
    """y' = y cos t, y(0) = 1 has y = exp(sin t); measured over h = 0.1 .. 0.1/32."""
    f = lambda t, y, args: y * jnp.cos(t)
    T = 2.0
    errors, hs = [], []
    for k in range(6):
        steps = 10 * 2**k
        h = T / steps
        _, ys = rk4_integrate(f, jnp.asarray(1.0), 0.0, h, steps, save_every=steps)
        errors.append(abs(float(ys[-1]) - np.exp(np.sin(T))))
        hs.append(h)
    slopes = np.diff(np.log(errors)) / np.diff(np.log(hs))
    order = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    print(f"RK4 measured order {order:.4f}, pairwise slopes {np.round(slopes, 3)}")
    assert abs(order - 4.0) <= ORDER_TOL, (order, slopes)
    assert np.all(np.abs(slopes - 4.0) <= 2 * ORDER_TOL), slopes


def test_rk4_step_on_pytree_state():
    f = lambda t, y, args: {"a": y["b"], "b": -y["a"] * args}
    y = rk4_step(f, 0.0, {"a": jnp.asarray(1.0), "b": jnp.asarray(0.0)}, 1e-2, 1.0)
    # exact: cos(h), -sin(h); local error O(h^5)
    assert abs(float(y["a"]) - np.cos(1e-2)) < 1e-11
    assert abs(float(y["b"]) + np.sin(1e-2)) < 1e-11


def _closed_loop(robot, estimate, Kp, Kv):
    """The arm under feedback (3.1) with u_ff = 0 and the disturbance (3.7)."""

    def f(t, y, args):
        q, qd = y[:3], y[3:]
        q_d, qd_d, qdd_d = desired(t)
        Ahat = jilc.mass_matrix(estimate, q)
        u = Ahat @ (qdd_d + Kv @ (qd_d - qd) + Kp @ (q_d - q)) + disturbance(t)
        return jnp.concatenate([qd, jilc.forward_dynamics(robot, q, qd, u)])

    return f


@pytest.fixture(scope="module")
def closed_loop():
    robot = jilc.paper_robot()
    estimate = jilc.paper_estimate()
    Kp, Kv = 120.0 * np.eye(3), 60.0 * np.eye(3)
    f = _closed_loop(robot, estimate, Kp, Kv)
    q0, qd0, _ = desired(0.0)
    y0 = jnp.concatenate([q0, qd0])
    f_jit = jax.jit(lambda t, y: f(t, y, None))
    sol = solve_ivp(
        lambda t, y: np.asarray(f_jit(t, y)),
        (0.0, 1.0), np.asarray(y0), method="DOP853", rtol=DOP853_RTOL, atol=1e-14,
    )
    assert sol.success
    return f, y0, sol.y[:, -1]


@pytest.mark.slow
def test_closed_loop_arm_matches_dop853_and_error_shrinks_16x(closed_loop):
    f, y0, y_ref = closed_loop
    errs = {}
    for h in (1e-3, 5e-4):
        steps = int(round(1.0 / h))
        _, ys = jax.jit(lambda y: rk4_integrate(f, y, 0.0, h, steps, save_every=steps))(y0)
        errs[h] = float(np.max(np.abs(np.asarray(ys[-1]) - y_ref)))
    assert errs[1e-3] < 1e-6, errs
    ratio = errs[1e-3] / errs[5e-4]
    print(f"RK4 closed loop vs DOP853: errors {errs}, ratio {ratio:.2f}")
    assert 16.0 * 0.75 <= ratio <= 16.0 * 1.25, (ratio, errs)


# --- the engine's own trial against DOP853 -----------------------------------------

ENGINE_T = 1.0  # [s] the first second of the trial: N = 500 and 1000 samples below
ENGINE_DTS = (2e-3, 1e-3)  # coarse, fine
# Bound on the engine's error at the fine dt = 1e-3: measured 1.8e-9 (3.2e-8 at 2e-3),
# an RK4 error constant of about 2e3; an integrator of lower order would be far above.
ENGINE_ATOL_FINE = 1e-8


@pytest.fixture(scope="module")
def engine_closed_loop_reference():
    """DOP853 (rtol 1e-12) of the arm under feedback (3.1), u_ff = 0 and eta (3.7),
    built from jilc.bench.numpy_ref's dynamics (no code shared with the engine)."""
    from jilc.bench import numpy_ref as nr

    robot, estimate = jilc.paper_robot(), jilc.paper_estimate()
    gains = jilc.paper_gains("set1")
    Kp, Kv = np.asarray(gains.Kp), np.asarray(gains.Kv)

    def f(t, y):
        q, qd = y[:3], y[3:]
        q_d, qd_d, qdd_d = nr.reference(t)
        Ahat = nr.mass_matrix(estimate, q)
        u = Ahat @ (qdd_d + Kv @ (qd_d - qd) + Kp @ (q_d - q)) + nr.disturbance(t)
        return np.concatenate([qd, nr.forward_dynamics(robot, q, qd, u)])

    q0, qd0, _ = nr.reference(0.0)
    sol = solve_ivp(f, (0.0, ENGINE_T), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=DOP853_RTOL, atol=1e-14, dense_output=True)
    assert sol.success
    return robot, estimate, gains, sol.sol


@pytest.mark.slow
def test_engine_trial_matches_dop853_and_error_shrinks_16x(engine_closed_loop_reference):
    """The first trial (u_0 = 0) of run_ilc, nothing cut (eps = 1e9, "bea" and "ilc"):
    its sampled q is RK4 of the closed loop, so it approaches DOP853 at fourth order."""
    robot, estimate, gains, dense = engine_closed_loop_reference
    errs = {}
    for dt in ENGINE_DTS:
        res = jilc.run_ilc(robot, estimate, gains, ["bea", "ilc"], dt=dt, T=ENGINE_T, eps=1e9,
                           max_iterations=1)
        assert not res.cut.any() and not res.diverged.any()
        assert res.t.size == round(ENGINE_T / dt) + 1
        # nothing is cut, so the BEA run is the ILC run
        np.testing.assert_allclose(res.q[0], res.q[1], rtol=0, atol=1e-13)
        ref = dense(res.t)[:3].T  # (N+1, 3) positions
        errs[dt] = float(np.max(np.abs(res.q[0] - ref)))
    coarse, fine = ENGINE_DTS
    ratio = errs[coarse] / errs[fine]
    print(f"engine trial vs DOP853: errors {errs}, ratio {ratio:.2f}")
    assert errs[fine] < ENGINE_ATOL_FINE, errs
    assert 16.0 * 0.75 <= ratio <= 16.0 * 1.25, (ratio, errs)


def test_the_scanned_stages_are_the_same_rk4_step():
    """rk4_scan (the stages in one lax.scan, the smooth trial's) equals rk4_step steps on a
    nonlinear, time-varying pytree ODE, and has order four on the exact solution."""
    from jilc.engine.integrate import RK4_NODES, rk4_scan

    with jax.enable_x64(True):
        def f(t, y, args):
            return {"a": jnp.cos(t) * y["b"], "b": -jnp.sin(y["a"]) + 0.1 * t}

        y0, t0, h = {"a": jnp.asarray([0.3, -1.2]), "b": jnp.asarray([0.5, 2.0])}, 0.2, 0.05
        nodes = jnp.asarray(RK4_NODES)
        scanned, _ = rk4_scan(lambda r, y, aux: (f(t0 + (r // 4 + nodes[r % 4]) * h, y, None), aux), y0, h, steps=3)
        y = y0
        for s in range(3):
            y = rk4_step(f, t0 + s * h, y, h)
        for k in y:
            np.testing.assert_allclose(scanned[k], y[k], rtol=1e-14, atol=1e-15)

        def error(h):  # y' = -y t: y(t) = exp(-t^2 / 2)
            y, _ = rk4_scan(lambda r, y, aux: (-y * ((r // 4 + nodes[r % 4]) * h), aux), jnp.asarray(1.0), h,
                            steps=int(round(1.0 / h)))
            return abs(float(y) - np.exp(-0.5))

        assert 15.0 < error(0.02) / error(0.01) < 17.0  # 2^4
