"""The smooth trial (engine/smooth.py) is the engine's trial where nothing is cut: the
tuner's surrogate with a sharp stop reproduces the engine's u_1 for BEA and CO runs,
and its weights follow the stop rules' margins."""

from __future__ import annotations

import numpy as np

import jilc
from jilc.tune.run import _problem
from jilc.tune.surrogate import SurrogateSettings, make_trial

TOL = 1e-9  # the surrogate against the engine (the bound)
CASE = dict(T=1.0, dt=2e-2, eps=1.0, co_margin=1.0)


def _engine_u1(robot, estimate, algos, kw):
    """u_1 of each run (after trial 0), from the engine's checkpoint."""
    states = []
    res = jilc.run_ilc(robot, estimate, jilc.stack_gains([jilc.paper_gains("set2")] * len(algos)), algos,
                       max_iterations=2, checkpoint=lambda s: states.append(s["u"]), **kw)
    assert not res.cut[:, 0].any()  # the trial the comparison is of is not cut
    return states[0], res  # (N+1, B, n)


SET2 = {f: np.diag(np.asarray(getattr(jilc.paper_gains("set2"), f))) for f in jilc.Gains._fields}  # per-joint


def _case(algos, sharpness, **extra):
    """(engine's u_1, its result, the surrogate's trial, N) of set 2 on ``algos`` with the
    calibrated model at CASE plus ``extra`` run_ilc settings."""
    robot, estimate, kw = jilc.calibrated_model()
    kw = {**kw, **CASE, **extra}
    u1, res = _engine_u1(robot, estimate, algos, kw)
    trial, N = make_trial(_problem(robot, estimate, algos, np.ones((1, 3)), kw),
                          SurrogateSettings(dt=kw["dt"], sharpness=sharpness))
    return u1, res, trial, N


def test_the_surrogate_with_a_sharp_stop_is_the_engines_trial_for_bea_and_co():
    import jax

    u1, res, trial, N = _case(["bea", "co"], 1e-6)
    with jax.enable_x64(True):
        u_next, out = jax.jit(trial)(SET2, np.zeros((N + 1, 2, 3)))
    np.testing.assert_allclose(np.asarray(u_next), u1, rtol=0, atol=TOL * np.abs(u1).max())
    np.testing.assert_array_equal(np.asarray(out.cut), 0.0)
    np.testing.assert_allclose(np.asarray(out.max_abs_error), res.max_abs_error[:, 0].max(axis=-1), rtol=TOL)


def test_a_blunt_stop_weighs_learning_by_the_margin():
    """With tau of the order of the margins, w_j < 1: the surrogate's u_1 is the engine's
    scaled per sample by w_j in (0, 1), never above it."""
    import jax

    u1, _, trial, N = _case(["bea"], 0.5)
    with jax.enable_x64(True):
        u_next, out = jax.jit(trial)(SET2, np.zeros((N + 1, 1, 3)))
    ratio = np.asarray(u_next)[1:, 0] / u1[1:, 0]
    w = ratio[np.abs(u1[1:, 0]) > 1e-6]
    assert np.all(w > 0.0) and np.all(w < 1.0)
    assert 0.0 < float(out.cut[0]) < 1.0


def test_the_surrogate_measures_with_the_engines_encoder():
    """With an encoder (noise and quantisation), the surrogate's trial 0 reads the engine's
    noise and learns from the measured samples: with a sharp stop its u_1 is the
    engine's; trial 1 draws other noise, and a quantised reading keeps a gradient."""
    import jax

    u1, _, trial, N = _case(["bea", "co"], 1e-6, sensor="encoder", sensor_sigma=1e-3, sensor_quantum=1e-4,
                            savgol_window=7, seed=3)
    with jax.enable_x64(True):
        run = jax.jit(trial)
        u_next, out = run(SET2, np.zeros((N + 1, 2, 3)), 0)
        u_other, _ = run(SET2, np.zeros((N + 1, 2, 3)), 1)
        _, grad = jax.jvp(lambda kp: trial({**SET2, "Kp": kp}, np.zeros((N + 1, 2, 3)), 0)[1].log_error,
                          (SET2["Kp"],), (np.ones(3),))  # d log S / d Kp along (1, 1, 1)
    np.testing.assert_allclose(np.asarray(u_next), u1, rtol=0, atol=TOL * np.abs(u1).max())
    assert np.abs(np.asarray(u_next) - np.asarray(u_other)).max() > 1e-3 * np.abs(u1).max()  # trial 1's noise
    assert np.all(np.isfinite(np.asarray(grad))) and np.abs(np.asarray(grad)).max() > 0


def test_the_surrogate_draws_the_engines_trial_varying_disturbances():
    """eta's amplitude, the noise torque and the initial-state error of trial 0 are the
    engine's in the surrogate: with a sharp stop its u_1 is the engine's; trial 1 draws
    others."""
    import jax

    u1, _, trial, N = _case(["bea", "co"], 1e-6, eta_amplitude_sigma=0.2, noise_torque_sigma=0.05,
                            noise_torque_cutoff=5.0, initial_error_sigma=1e-3, seed=5)
    with jax.enable_x64(True):
        run = jax.jit(trial)
        u_next, _ = run(SET2, np.zeros((N + 1, 2, 3)), 0)
        u_other, _ = run(SET2, np.zeros((N + 1, 2, 3)), 1)
    np.testing.assert_allclose(np.asarray(u_next), u1, rtol=0, atol=TOL * np.abs(u1).max())
    assert np.abs(np.asarray(u_next) - np.asarray(u_other)).max() > 1e-3 * np.abs(u1).max()  # trial 1's draws


def test_a_quantised_reading_passes_the_derivative_straight_through():
    """sensor.quantise: Q_delta(x) = delta round(x / delta) (x itself where delta = 0), its
    derivative 1 (round's is 0 almost everywhere)."""
    import jax

    from jilc.engine.components.sensor import quantise

    with jax.enable_x64(True):
        assert float(quantise(0.1234, 0.01)) == 0.01 * round(0.1234 / 0.01)
        assert float(quantise(0.1234, 0.0)) == 0.1234
        assert float(jax.grad(quantise)(0.1234, 0.01)) == 1.0
