"""The real arm (docs/robust.md): torque saturation by hand-checkable cases, the
encoder's derivative filters against SciPy, the noise statistics, reproducible draws
(alone, in a batch, in sub-batches, resumed), the initial-state error, and the
one-line errors of bad options."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jilc
from jilc.engine.batch import prepare
from jilc.engine.components import actuator, derivatives, q_filter, randomness
from jilc.engine.components.sensor import Encoder, SensorParams, read
from jilc.engine.memory import device_bytes, host_bytes

SHORT = dict(dt=4e-2, T=2.0, max_iterations=3, mu=0.02)
ROUNDING = 1e-12  # a run alone against the same run in a batch (tests/test_ilc.py's BATCH_RTOL)
PREP = {k: v for k, v in SHORT.items() if k != "max_iterations"}  # prepare takes no loop option


@pytest.fixture(scope="module")
def model():
    return jilc.calibrated_model()


def _gains(names):
    return jilc.stack_gains([jilc.paper_gains(g) for g in names])


def test_saturation_clips_the_total_command_per_joint_and_flags_it():
    tau_max = (jnp.array([1.0, 1.0]), jnp.array([2.0, jnp.inf]), jnp.array([0.5, 0.5]))
    u = [jnp.array([0.4, -3.0]), jnp.array([-1.0, 50.0]), jnp.array([0.1, 0.2])]
    fb = [jnp.array([0.5, 1.0]), jnp.array([-1.5, 0.0]), jnp.array([0.3, 0.0])]
    tau, beyond = actuator.command(actuator.Saturating(), actuator.ActuatorParams(tau_max), u, fb)
    # run 0: 0.9 (inside), -2.5 -> -2, 0.4 (inside); run 1: -2 -> -1, 50 (unlimited), 0.2
    np.testing.assert_array_equal(np.stack(tau), [[0.9, -1.0], [-2.0, 50.0], [0.4, 0.2]])
    np.testing.assert_array_equal(beyond, [True, True])
    tau, beyond = actuator.command(actuator.Ideal(), None, u, fb)
    assert beyond is None and np.array_equal(np.stack(tau), np.stack(u) + np.stack(fb))


@pytest.fixture(scope="module")
def zero_limit(model):
    """set1 and set3 with every joint's torque limited to 0, set1 unlimited (inf), all
    with the same seed's initial-state errors; and set1 without a limit."""
    robot, estimate, kw = model
    opts = {**kw, **SHORT, "initial_error_sigma": 1e-3, "seed": 7}
    limited = jilc.run_ilc(robot, estimate, _gains(["set1", "set3", "set1"]), "ilc",
                           torque_limit=[[0.0] * 3, [0.0] * 3, [np.inf] * 3], **opts)
    free = jilc.run_ilc(robot, estimate, _gains(["set1"]), "ilc", **opts)
    return limited, free


def test_a_zero_torque_limit_leaves_the_arm_to_gravity_whatever_the_gains(zero_limit):
    limited, free = zero_limit
    N = len(limited.t) - 1
    # no torque reaches the joints: both gain sets' arms fall the same way
    np.testing.assert_array_equal(limited.q[0], limited.q[1])
    assert np.abs(limited.q[0] - free.q[0]).max() > 0.1
    # the command is nonzero at every sample after the first (e != 0): saturated throughout
    dt = limited.dt
    assert np.all(limited.saturated_time[:2] >= N * dt - 1e-12)
    assert np.all(limited.saturated_time[:2] <= (N + 1) * dt + 1e-12)


def test_an_infinite_limit_is_no_limit(zero_limit):
    limited, free = zero_limit
    assert np.all(limited.saturated_time[2] == 0.0) and free.saturated_time is None
    np.testing.assert_allclose(limited.u[2], free.u[0], rtol=ROUNDING, atol=ROUNDING * np.abs(free.u).max())
    np.testing.assert_allclose(limited.max_abs_error[2], free.max_abs_error[0], rtol=1e-10)


def test_each_trial_starts_at_q_d0_plus_its_drawn_initial_error(zero_limit, model):
    limited, free = zero_limit
    q_d0 = np.asarray(jilc.desired(0.0)[0])
    k = int(free.iterations[0])  # result.q is the last trial's
    key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(7), k), randomness.STREAMS["initial"])
    delta = 1e-3 * np.asarray(jax.random.normal(key, (3,), jnp.float64))
    np.testing.assert_allclose(free.q[0, 0], q_d0 + delta, rtol=0, atol=1e-15)


def test_the_savgol_and_central_derivatives_are_scipys():
    rng = np.random.default_rng(0)
    dt = 1e-2
    y = np.sin(np.arange(300) * dt * 3.0)[:, None, None] + 1e-4 * rng.normal(size=(300, 2, 3))
    for window, order in ((3, 2), (21, 3)):
        for d in (1, 2):
            ours = np.asarray(derivatives.savgol(jnp.asarray(y), window, order, d, dt))
            ref = scipy.signal.savgol_filter(y, window, order, deriv=d, delta=dt, axis=0, mode="interp")
            np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    central = np.asarray(derivatives.savgol(jnp.asarray(y), 3, 2, 1, dt))
    np.testing.assert_allclose(central, np.gradient(y, dt, axis=0, edge_order=2), rtol=1e-10, atol=1e-10)


def test_the_lowpass_derivative_is_filtfilt_then_central_differences():
    rng = np.random.default_rng(1)
    dt, cutoff = 1e-2, np.array([5.0, 8.0, 12.0])
    y = np.cumsum(rng.normal(size=(200, 2, 3)), axis=0) * 1e-3
    qp = q_filter.params(2, cutoff, dt)
    yd, ydd = derivatives.rates(Encoder(derivative="lowpass"), SensorParams((), (), qp), jnp.asarray(y), dt)
    for b in range(3):
        bb, aa = scipy.signal.butter(2, cutoff[b], fs=1 / dt)
        smooth = scipy.signal.filtfilt(bb, aa, y[:, :, b], axis=0)
        np.testing.assert_allclose(np.asarray(yd)[:, :, b], np.gradient(smooth, dt, axis=0, edge_order=2),
                                   rtol=1e-7, atol=1e-9)
        ref = scipy.signal.savgol_filter(smooth, 3, 2, deriv=2, delta=dt, axis=0, mode="interp")
        np.testing.assert_allclose(np.asarray(ydd)[:, :, b], ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())


@pytest.mark.parametrize("derivative", ["savgol", "central", "lowpass"])
def test_the_update_in_blocks_is_the_update_of_every_sample_at_once(model, derivative):
    """measured.update (blocks of UPDATE_BLOCK samples, a remainder, the two ends) adds
    measured.steps (every sample at once) where j < j*, to rounding; 1,001 samples:
    15 blocks of 64 and a remainder of 20 between the ends' 10 each (window 21)."""
    from jilc.engine.measured import steps, update
    from jilc.engine.thresholds import UPDATE_BLOCK
    from jilc.engine.trial import models

    robot, estimate, kw = model
    B = 5
    extra = dict(derivative_cutoff=20.0) if derivative == "lowpass" else {}
    batch = prepare(robot, estimate, _gains(["set1", "set2", "set3", "set1", "set2"]), ["bea", "co", "ilc", "bea", "co"],
                    **{**kw, "dt": 2e-3, "T": 2.0}, sensor="encoder", derivative=derivative, **extra)
    st, p = batch.st, batch.p
    M = st.N + 1
    assert M == 1001 and UPDATE_BLOCK == 64
    rng = np.random.default_rng(4)
    t = np.arange(st.samples)[:, None] * st.dt_eff
    with jax.enable_x64(True):
        y = tuple(jnp.asarray(np.sin((i + 1) * t + np.arange(B)) + 1e-4 * rng.normal(size=(st.samples, B)))
                  for i in range(st.n))
        u = tuple(jnp.asarray(rng.normal(size=(st.samples, B))) for _ in range(st.n))
        j_star = jnp.asarray([M, 5, 500, M - 3, 0], jnp.int32)  # whole, in the head, mid-block, in the tail, none
        active = jnp.asarray([True, True, True, True, False])
        ours = jax.jit(lambda p, u, y: update(st, p, models(st, p), u, y, j_star, active))(p, u, y)
        step = np.asarray(jax.jit(lambda p, y: steps(st, p, models(st, p), y))(p, y))  # (M, n, B)
    learns = np.asarray(active) & (np.arange(M)[:, None] < np.asarray(j_star))
    for i in range(st.n):
        ref = np.array(u[i])
        ref[:M] = np.where(learns, ref[:M] + step[:, i], ref[:M])
        np.testing.assert_allclose(np.asarray(ours[i]), ref, rtol=0, atol=1e-12 * np.abs(step).max())
        assert np.array_equal(np.asarray(ours[i])[M:], np.asarray(u[i])[M:])  # the padding keeps u_k
        assert np.array_equal(np.asarray(ours[i])[:, 4], np.asarray(u[i])[:, 4])  # an inactive run
        assert np.array_equal(np.asarray(ours[i])[5:, 1], np.asarray(u[i])[5:, 1])  # j >= j*


def test_quantisation_rounds_to_the_encoders_resolution():
    p = SensorParams(sigma=(), quantum=(jnp.array([0.01, 0.0]),))
    y = read(Encoder(quantised=True), p, [jnp.array([0.0149, 0.0149])], [jnp.array([0.0002, 0.0])])
    np.testing.assert_allclose(np.asarray(y[0]), [0.02, 0.0149], rtol=0, atol=1e-15)  # 0.0151 -> 0.02; run 1 unquantised


def test_the_sensor_noise_has_its_sigma_and_is_independent_across_runs_and_trials(model):
    robot, estimate, kw = model
    sigma = np.array([1e-4, 1e-3, 1e-3, 0.0])
    batch = prepare(robot, estimate, _gains(["set1"] * 4), "bea", **{**kw, "dt": 2e-3, "T": 2.0},
                    sensor="encoder", sensor_sigma=sigma[:, None] * np.ones(3), seed=np.array([1, 2, 3, 4]),
                    noise_torque_sigma=0.05, noise_torque_cutoff=5.0)
    with jax.enable_x64(True):
        draw = jax.jit(lambda k: randomness.draw(batch.st, batch.p, k)[:2])
        draws = [draw(jnp.full((4,), k, jnp.int32)) for k in (0, 1)]
    trials = [np.stack([np.asarray(x)[: batch.st.N + 1] for x in d[0]]) for d in draws]  # (n, N + 1, B) each
    # the band-limited noise torque has the std asked for (its 5 Hz band: few independent samples)
    torque = np.concatenate([np.stack([np.asarray(x)[: batch.st.N + 1] for x in d[1]]).ravel() for d in draws])
    assert abs(torque.std() / 0.05 - 1) < 0.15
    M = 3 * (batch.st.N + 1)
    for b in range(3):
        z = trials[0][:, :, b].ravel() / sigma[b]
        assert abs(z.mean()) < 4 / np.sqrt(M) and abs(z.var() - 1) < 4 * np.sqrt(2 / M)
    assert np.all(trials[0][:, :, 3] == 0.0)
    corr = lambda a, b: np.corrcoef(a.ravel(), b.ravel())[0, 1]  # noqa: E731
    assert abs(corr(trials[0][:, :, 1], trials[0][:, :, 2])) < 4 / np.sqrt(M)  # across runs
    assert abs(corr(trials[0][:, :, 1], trials[1][:, :, 1])) < 4 / np.sqrt(M)  # across trials
    assert abs(corr(trials[0][:, :-1, 1], trials[0][:, 1:, 1])) < 4 / np.sqrt(M)  # across samples


NOISY = dict(sensor="encoder", sensor_sigma=1e-4, sensor_quantum=1e-5, eta_amplitude_sigma=0.2,
             noise_torque_sigma=0.5, noise_torque_cutoff=5.0, initial_error_sigma=1e-3)


def _noisy(model, idx, **extra):
    robot, estimate, kw = model
    algos, seeds = ["bea", "co", "ilc"], np.array([3, 4, 5])
    return jilc.run_ilc(robot, estimate, _gains(["set1"] * len(idx)), [algos[i] for i in idx],
                        seed=seeds[idx], **{**kw, **SHORT, **NOISY, **extra})


def _same(a, i, b, j, rtol=ROUNDING):
    assert a.iterations[i] == b.iterations[j] and a.converged[i] == b.converged[j]
    np.testing.assert_array_equal(a.cut[i], b.cut[j])
    np.testing.assert_allclose(a.max_abs_error[i], b.max_abs_error[j], rtol=rtol)
    np.testing.assert_allclose(a.u[i], b.u[j], rtol=rtol, atol=rtol * np.abs(b.u[j]).max())
    np.testing.assert_allclose(a.q[i], b.q[j], rtol=rtol, atol=1e-12)


def test_a_runs_draws_are_the_same_alone_in_a_batch_in_sub_batches_and_resumed(model):
    states = []
    keep = lambda s: states.append({k: np.array(v) for k, v in s.items()})  # noqa: E731
    batch = _noisy(model, [0, 1, 2], checkpoint=keep)
    alone = _noisy(model, [1], checkpoint=lambda s: None)
    _same(batch, 1, alone, 0)
    N, K = int(round(SHORT["T"] / SHORT["dt"])), SHORT["max_iterations"]
    budget = host_bytes(3, N, 3, K, checkpoint=True) + device_bytes(1, N, 3)  # one run per sub-batch
    split = _noisy(model, [0, 1, 2], memory_budget=budget, checkpoint=lambda s: None)
    for b in range(3):
        _same(batch, b, split, b)
    resumed = _noisy(model, [0, 1, 2], resume_from=states[1], checkpoint=lambda s: None)
    for b in range(3):
        _same(batch, b, resumed, b, rtol=0.0)
    # the encoder's readings are multiples of its resolution
    assert np.allclose(batch.q / 1e-5, np.round(batch.q / 1e-5), rtol=0, atol=1e-6)


@pytest.mark.parametrize("option, value, message", [
    ("sensor_sigma", -1e-4, "sensor_sigma: must be finite and >= 0, got -0.0001"),
    ("torque_limit", [-1.0, 1.0, 1.0], "torque_limit: must be >= 0 (inf: no limit), got -1.0"),
    ("seed", 1.5, "seed: must be an integer or 1 integers, got 1.5"),
    ("seed", "one", "seed: must be an integer or 1 integers, got 'one'"),
    ("savgol_window", 4, "savgol_window: must be odd"),
    ("derivative", "spline", "derivative: unknown name 'spline'"),
    ("noise_torque_sigma", 0.5, "noise_torque_cutoff: the noise torque needs a band [Hz], got None"),
    ("eta_amplitude_sigma", -0.1, "eta_amplitude_sigma: must be finite and >= 0"),
])
def test_bad_real_arm_options_are_one_line_errors_naming_the_option(model, option, value, message):
    robot, estimate, kw = model
    extra = {"sensor": "encoder"} if option in ("sensor_sigma", "savgol_window", "derivative") else {}
    with pytest.raises(ValueError) as err:
        prepare(robot, estimate, _gains(["set1"]), "bea", **{**kw, **PREP, **extra, option: value})
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_digital_control_with_hold_delay_and_saturation_matches_the_numpy_reference():
    """Two trials of a digital controller (period 3 samples, input delay 2 control
    samples) with a binding torque limit, against jilc/bench/numpy_ref.py's trial."""
    from jilc.bench import numpy_ref as nr

    robot, estimate = jilc.paper_robot(), jilc.paper_estimate()
    set1 = jilc.paper_gains("set1")
    opts = dict(dt=4e-2, T=2.0, algorithm="ilc", max_iterations=2, mu=1e-12, torque_limit=[1.0, 4.0, 1.0])
    limit = opts.pop("torque_limit")
    res = jilc.run_ilc(robot, estimate, set1, opts.pop("algorithm"), torque_limit=limit, control_period=0.12,
                       input_delay=2, **opts)
    ref = nr.run(robot, estimate, *set1, algorithm="ilc", torque_limit=limit, control_period=3, input_delay=2, **opts)
    np.testing.assert_allclose(res.max_abs_error[0], ref["max_abs_error"], rtol=1e-9)
    np.testing.assert_allclose(res.u[0], ref["u_last"], rtol=0, atol=1e-9 * np.abs(ref["u_last"]).max())
    assert np.all(res.saturated_time[0] > 0)  # the limit binds
    # the hold and the delay make a difference the comparison sees
    cont = nr.run(robot, estimate, *set1, algorithm="ilc", torque_limit=limit, **opts)
    assert np.abs(cont["max_abs_error"] - ref["max_abs_error"]).max() > 1e-3


@pytest.mark.parametrize("option, value, message", [
    ("control_period", 0.05, "control_period: must be a positive multiple of the step dt_eff = 0.04 s (to 0.1 % "
                       "of a step), got 0.05"),
    ("input_delay", 30, "input_delay: 30 control samples of 0.08 s are longer than the trial T = 2 s"),
])
def test_bad_timing_is_a_one_line_error(model, option, value, message):
    robot, estimate, kw = model
    extra = {"control_period": 0.08, option: value}
    with pytest.raises(ValueError) as err:
        prepare(robot, estimate, _gains(["set1"]), "bea", **{**kw, **PREP, **extra})
    assert str(err.value) == message


# --- the config keys and the robust preset (docs/robust.md) ---------------------------


def _compose(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jilc.app import schema  # noqa: F401  (registers the structured config)
    from jilc.app.paths import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="config", overrides=list(overrides)), resolve=True)


def test_the_robust_preset_crosses_noise_limits_and_disturbances_in_one_batch():
    from jilc.app.experiment import build_experiment

    exp = build_experiment(_compose(["+experiment=robust"]))
    assert exp.batch == 108 and exp.kwargs["sensor"] == "encoder"
    sigma, limit = exp.kwargs["sensor_sigma"], exp.kwargs["torque_limit"]
    assert sorted(set(sigma[:, 0])) == [0.0, 1e-4, 1e-3]
    assert {tuple(x) for x in limit} == {(np.inf,) * 3, (1.0, 4.0, 1.0)}
    assert sorted(set(exp.kwargs["eta_amplitude_sigma"])) == [0.0, 0.2]
    assert exp.gain_sets[0] == "set1 sensor_sigma=0.0 torque_limit=none disturbance=off"
    # runs of one condition differ in gain set and algorithm only
    assert exp.algorithms[:9] == ("bea", "co", "ilc") * 3 and np.all(sigma[:36] == 0.0)


@pytest.mark.parametrize("override, message", [
    ("arm.sensor=encoder arm.sensor_sigma=-1e-4", "arm.sensor_sigma: must be finite and >= 0, got -0.0001"),
    ("arm.sensor_sigma=1e-4", "arm.sensor: sensor_sigma and sensor_quantum need sensor='encoder', got 'exact'"),
    ("arm.torque_limit=-1", "arm.torque_limit: must be >= 0 (inf: no limit), got -1.0"),
    ("arm.seed=1.5", "arm.seed: must be an integer or 6 integers, got 1.5"),
    ("arm.control_period=0.0015", "arm.control_period: must be a positive multiple of the step"),
    ("arm.control_period=0.002 arm.input_delay=5000", "arm.input_delay: 5000 control samples of 0.00200006 s are longer than the trial T = 6.28319 s"),
    ("arm.torque_limit=urdf", "arm.torque_limit: `urdf` needs robot=urdf"),
    ("arm.torque_rate_limit=[1,-2,1]", "arm.torque_rate_limit: must be >= 0 (inf: no limit), got -2.0"),
])
def test_bad_arm_keys_are_one_line_errors_naming_the_key(override, message):
    from jilc.app.errors import ConfigError
    from jilc.app.experiment import build_experiment

    with pytest.raises(ConfigError) as err:
        build_experiment(_compose(override.split()))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_the_robust_pages_claims_hold_on_the_committed_run():
    import json
    from pathlib import Path

    from jilc.results import robust

    summary = json.loads((Path(__file__).resolve().parents[1] / "docs" / "results" / "robust.json").read_text())
    rows = robust.robust_rows(summary)
    c = robust.claims(rows)
    assert c["runs"] == 108 and summary["dt"] == pytest.approx(2 * np.pi / round(2 * np.pi / 1e-3))
    assert c["off_free_all_converge"] and c["on_none_converge"]
    assert c["off_limited_runs"] == 27 and 0 <= c["off_limited_converge"] <= 27
    assert c["floor_limited_min"] <= c["floor_limited_max"]
    assert c["bea_inside"] and c["bea_first_unsaturated"] and c["others_first_saturated"] and c["bea_most_saturated"]
    assert c["bea_first_cut"]
    assert 0 <= c["noise_extra_min"] <= c["noise_extra_max"]
    # the floor by hand on one run: the median of its last 5 trials' max ||e||
    r = next(r for r in summary["runs"] if "disturbance=on" in r["gain_set"])
    e = np.asarray(r["max_error_norm"], dtype=float)
    f, k = robust.floor(r["max_error_norm"])
    assert f == np.median(e[-5:]) and e[k] <= 1.1 * f and np.all(e[:k] > 1.1 * f)


def test_a_urdf_robots_effort_limits_are_its_torque_limits():
    from jilc.app.experiment import _urdf_chain, build_experiment

    cfg = _compose(["+experiment=ur5_sines", "arm.torque_limit=urdf"])
    exp = build_experiment(cfg)
    effort = _urdf_chain(cfg).effort
    assert effort is not None and effort.shape == (exp.robot.n,) and np.all(effort > 0)
    np.testing.assert_array_equal(exp.kwargs["torque_limit"], effort)


def test_the_tuners_surrogate_saturates_as_the_engine_does():
    """Unconstrained runs with a binding torque limit: the surrogate's trials are the
    engine's (the same clip of u + u_fb inside the differentiable trial)."""
    from jilc.tune.objective import diag_gains
    from jilc.tune.run import _problem, perturbed_robot
    from jilc.tune.surrogate import SurrogateSettings, run_iterations

    robot, estimate, kw = jilc.calibrated_model()
    kw = {**kw, "T": 1.0, "dt": 2e-2, "torque_limit": [0.3, 1.0, 0.3]}
    factors = np.array([[1.0, 1.0, 1.0]])
    problem = _problem(robot, estimate, ["ilc"], factors, kw)
    assert problem.torque_limit.tolist() == [[0.3, 1.0, 0.3]]
    gains = diag_gains(jilc.paper_gains("set3"))
    out = jax.jit(lambda: run_iterations(problem, SurrogateSettings(dt=kw["dt"], iterations=2), gains))()
    res = jilc.run_ilc(perturbed_robot(robot, factors), estimate, jilc.paper_gains("set3"), "ilc",
                       **{**kw, "max_iterations": 2})
    assert np.all(res.saturated_time > 0)  # the limit binds in both trials
    np.testing.assert_allclose(np.asarray(out.max_abs_error).T, res.max_abs_error.max(axis=-1), rtol=1e-9)
    free = jax.jit(lambda: run_iterations(problem._replace(torque_limit=None), SurrogateSettings(
        dt=kw["dt"], iterations=2), gains))()
    assert np.abs(np.asarray(free.max_abs_error) - np.asarray(out.max_abs_error)).max() > 1e-3


def test_saturation_runs_pipelined_with_the_results_of_one_trial_per_call(model):
    robot, estimate, kw = model
    opts = {**kw, **SHORT, "torque_limit": [1.0, 4.0, 1.0]}
    piped = jilc.run_ilc(robot, estimate, _gains(["set1"]), "ilc", pipeline=3, **opts)
    single = jilc.run_ilc(robot, estimate, _gains(["set1"]), "ilc", pipeline=1, **opts)
    assert np.all(single.saturated_time > 0)
    np.testing.assert_allclose(piped.saturated_time, single.saturated_time, rtol=0, atol=1e-12)
    _same(piped, 0, single, 0)


def test_the_per_sample_normals_are_gaussian_and_depend_on_the_key_sample_and_joint_only():
    """randomness.sample_normals: entry (j, i, b) is a function of run b's stream key, j
    and i alone (the same for any number of rows and beside any other run), and the
    draws are standard normal (Kolmogorov-Smirnov against scipy.stats.norm)."""
    import scipy.stats

    normals = jax.jit(randomness.sample_normals, static_argnums=(1, 2, 3))
    with jax.enable_x64(True):
        k = jnp.asarray([[1, 2], [3, 4], [5, 6]], jnp.uint32)
        z = np.asarray(normals(k, 9, 3, jnp.float64))  # (9, 3, 3)
        longer = np.asarray(normals(k[::-1], 12, 3, jnp.float64))[:9, :, ::-1]
        big = np.asarray(normals(k[:1], 20000, 2, jnp.float64))[:, :, 0]
    assert z.shape == (9, 3, 3) and np.array_equal(z, longer)
    for i in range(2):  # each joint, and the even and odd samples (cos and sin of a pair)
        assert scipy.stats.kstest(big[:, i], "norm").pvalue > 0.01
        assert scipy.stats.kstest(big[i::2].ravel(), "norm").pvalue > 0.01
    assert abs(np.corrcoef(big[0::2, 0], big[1::2, 0])[0, 1]) < 4 / np.sqrt(10000)  # the pair's two


def test_the_scans_chunks_draw_the_noise_of_the_trial_long_draw(model):
    """The engine's trial draws the sensor's noise chunk by chunk (randomness.draw with
    in_scan, then sample_block): every chunk's rows are those of the trial-long draw,
    equal, and a block from an even start is those rows of sample_normals."""
    robot, estimate, kw = model
    batch = prepare(robot, estimate, _gains(["set1"] * 3), "bea", **{**kw, "dt": 2e-3, "T": 2.0},
                    sensor="encoder", sensor_sigma=np.array([1e-4, 1e-3, 0.0])[:, None] * np.ones(3),
                    seed=np.array([1, 2, 3]))
    st, p = batch.st, batch.p
    with jax.enable_x64(True):
        k = jnp.asarray([4, 0, 7], jnp.int32)
        full = jax.jit(lambda p, k: randomness.draw(st, p, k))(p, k)
        lazy = jax.jit(lambda p, k: randomness.draw(st, p, k, in_scan=True))(p, k)
        block = jax.jit(lambda p, d, s: randomness.sample_block(st, p, d, s, st.chunk))
        assert lazy.noise is None and lazy.noise_keys.shape == (3, 2) and (st.chunk, st.samples) == (16, 1008)
        for start in range(0, st.samples, st.chunk):
            rows = block(p, lazy, start)
            for i in range(st.n):
                assert np.array_equal(np.asarray(rows.noise[i]), np.asarray(full.noise[i])[start: start + st.chunk])
        keys = jnp.asarray([[1, 2], [3, 4]], jnp.uint32)
        normals = jax.jit(randomness.sample_normals, static_argnums=(1, 2, 3))
        some = jax.jit(lambda s: randomness.sample_normals(keys, 6, 3, jnp.float64, start=s))(jnp.int32(10))
        assert np.array_equal(np.asarray(some), np.asarray(normals(keys, 16, 3, jnp.float64))[10:16])


def test_the_real_arm_bench_times_every_option_off_and_on_in_one_run():
    """python -m jilc.bench --real-arm's rows (timings are not asserted): off first, the
    ratio of each variant to it, the limit binding, and the summary's ratio."""
    from jilc.bench.realarm import bench_real_arm, options, summary

    with jax.enable_x64(True):
        rows = bench_real_arm(2, 0.01, repeat=1, variants=["all"])
    assert [r["variant"] for r in rows] == ["off", "all"] and rows[0]["ratio_off"] == 1.0
    assert set(rows[1]["options"]) == {"sensor", "sensor_sigma", "sensor_quantum", "torque_limit",
                                       "control_period", "input_delay"}
    assert rows[1]["saturated_fraction"] > 0 and rows[0]["saturated_fraction"] == 0
    s = summary(rows)
    assert s["ratio"] == rows[1]["trial_steps_per_s"] / rows[0]["trial_steps_per_s"]
    assert options("zoh", 0.1)["control_period"] == pytest.approx(2 * 2 * np.pi / 63)  # 2 steps of T / N


@pytest.mark.slow
def test_the_real_arm_bench_over_processes_reports_each_variants_best():
    """--processes K: each variant's best trial-steps/s over the processes and its
    ratio to off's best (by hand on three made-up runs); a real run of 2 processes
    keeps each process's rows beside the bests."""
    import json
    import subprocess
    import sys

    from jilc.bench.realarm import best_rows

    def run(off, all_):
        return [dict(variant="off", trial_steps_per_s=off, s_per_iteration=1 / off, batch=2),
                dict(variant="all", trial_steps_per_s=all_, s_per_iteration=1 / all_, batch=2)]

    rows = best_rows([run(10.0, 4.0), run(5.0, 6.0), run(12.0, 3.0)])
    assert [r["trial_steps_per_s"] for r in rows] == [12.0, 6.0]
    assert [r["ratio_off"] for r in rows] == [1.0, 0.5] and rows[1]["s_per_iteration"] == 1 / 6.0
    done = subprocess.run([sys.executable, "-m", "jilc.bench", "--real-arm", "--batch", "2", "--dt", "0.01",
                           "--repeat", "1", "--variants", "all", "--processes", "2", "--json"],
                          capture_output=True, text=True, check=True, timeout=600)
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(out["processes"]) == 2 and [r["variant"] for r in out["real_arm"]] == ["off", "all"]
    for r in out["real_arm"]:
        per = sorted(p["real_arm"][[q["variant"] for q in p["real_arm"]].index(r["variant"])]["trial_steps_per_s"]
                     for p in out["processes"])
        assert r["trial_steps_per_s"] == per[-1]  # the best of two
    bad = subprocess.run([sys.executable, "-m", "jilc.bench", "--real-arm", "--processes", "0"],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and bad.stderr.strip().splitlines()[-1] == "--processes: must be >= 1, got 0"


def test_the_digital_feedback_reads_the_encoders_filtered_difference():
    """An encoder (sigma = 0: exact positions) with a digital controller: the feedback's
    velocity is the causal v_c = a v_{c-1} + (1 - a)(y_c - y_{c-1}) / T_c, a =
    exp(-2 pi f_v T_c): the component against scipy.signal.lfilter on the same samples,
    and a trial against the NumPy reference with the same estimate."""
    from jilc.bench import numpy_ref as nr
    from jilc.engine.components import timing

    rng = np.random.default_rng(0)
    y, Tc, a, v0 = rng.normal(size=(12, 2)), 0.05, 0.6, np.array([0.3, -0.2])
    kind = timing.Digital(period=1, estimate_velocity=True)
    h = timing.initial(kind, [jnp.asarray(y[0, i:i + 1]) for i in range(2)], [jnp.asarray(v0[i:i + 1]) for i in range(2)])
    p = timing.TimingParams(delay=jnp.zeros(1, jnp.int32), alpha=jnp.asarray([a]))
    v = []
    for j in range(1, 12):
        est, y_prev = timing.velocity(kind, p, h, [jnp.asarray(y[j, i:i + 1]) for i in range(2)], True, Tc)
        h = h._replace(v=est, y_prev=y_prev)
        v.append(np.concatenate(est))
    ref = scipy.signal.lfilter([(1 - a) / Tc], [1, -a], np.diff(y, axis=0), axis=0, zi=a * v0[None, :])[0]
    np.testing.assert_allclose(np.stack(v), ref, rtol=1e-12)

    robot, estimate, set1 = jilc.paper_robot(), jilc.paper_estimate(), jilc.paper_gains("set1")
    opts = dict(dt=4e-2, T=2.0, max_iterations=1, mu=1e-12)
    f_v, period = 2.0, 3
    res = jilc.run_ilc(robot, estimate, set1, "ilc", sensor="encoder", control_period=period * 0.04,
                       input_delay=1, velocity_cutoff=f_v, **opts)
    alpha = np.exp(-2 * np.pi * f_v * period * 0.04)
    ref = nr.run(robot, estimate, *set1, algorithm="ilc", control_period=period, input_delay=1,
                 velocity_alpha=alpha, **opts)
    np.testing.assert_allclose(res.max_abs_error[0], ref["max_abs_error"], rtol=1e-9)
    exact = nr.run(robot, estimate, *set1, algorithm="ilc", control_period=period, input_delay=1, **opts)
    assert np.abs(exact["max_abs_error"] - ref["max_abs_error"]).max() > 1e-4  # the estimate makes a difference


def test_the_rate_limit_keeps_each_torque_within_r_dt_of_the_last_samples():
    """Hand-checkable: the clipped command, then the band around the previous sample's
    torque (r dt = 0.5 and unlimited); sample 0 is free."""
    p = actuator.ActuatorParams(tau_max=(jnp.array([1.0, 1.0]), jnp.array([jnp.inf, jnp.inf])),
                                rate_step=(jnp.array([0.5, 0.5]), jnp.array([jnp.inf, 0.5])))
    kind = actuator.Saturating(rate=True)
    u, fb = [jnp.array([2.0, 0.2]), jnp.array([3.0, -3.0])], [jnp.zeros(2), jnp.zeros(2)]
    prev = [jnp.array([0.0, 0.0]), jnp.array([1.0, 1.0])]
    tau, beyond = actuator.command(kind, p, u, fb, prev, jnp.array([False, False]))
    # joint 0: clip 2 -> 1, band [-0.5, 0.5] -> 0.5; 0.2 inside; joint 1: 3 free; -3 -> 1 - 0.5
    np.testing.assert_array_equal(np.stack(tau), [[0.5, 0.2], [3.0, 0.5]])
    np.testing.assert_array_equal(beyond, [True, True])
    tau, beyond = actuator.command(kind, p, [jnp.array([0.3, 0.2]), jnp.array([1.2, 1.0])], fb, prev,
                                   jnp.array([False, True]))
    np.testing.assert_array_equal(np.stack(tau), [[0.3, 0.2], [1.2, 1.0]])
    np.testing.assert_array_equal(beyond, [False, False])
    tau, _ = actuator.command(kind, p, u, fb, prev, jnp.array([True, True]))  # sample 0: the limit only
    np.testing.assert_array_equal(np.stack(tau), [[1.0, 0.2], [3.0, -3.0]])


@pytest.mark.parametrize("timing", [{}, {"control_period": 3}], ids=["continuous", "digital"])
def test_the_rate_limit_matches_the_numpy_reference(timing):
    """Two trials with a binding rate limit, continuous feedback and a digital controller
    (period 3 samples), against jilc/bench/numpy_ref.py. Low feedback gains (Kp = 4,
    Kv = 2): with set 1's at this coarse step the continuous feedback chatters against
    the band and rounding differences double every sample."""
    from jilc.bench import numpy_ref as nr

    robot, estimate, set1 = jilc.paper_robot(), jilc.paper_estimate(), jilc.paper_gains("set1")
    gains = jilc.Gains(4.0 * np.eye(3), 2.0 * np.eye(3), set1[2], set1[3])
    opts = dict(dt=4e-2, T=2.0, max_iterations=2, mu=1e-12)
    rate = [10.0, 40.0, 10.0]  # [N m / s]: 0.4, 1.6, 0.4 N m per sample
    eng = {"control_period": 0.04 * timing["control_period"]} if timing else {}
    res = jilc.run_ilc(robot, estimate, gains, "ilc", torque_rate_limit=rate, **eng, **opts)
    ref = nr.run(robot, estimate, *gains, algorithm="ilc", torque_rate_limit=rate, **timing, **opts)
    np.testing.assert_allclose(res.max_abs_error[0], ref["max_abs_error"], rtol=1e-9)
    np.testing.assert_allclose(res.u[0], ref["u_last"], rtol=0, atol=1e-9 * np.abs(ref["u_last"]).max())
    assert np.all(res.saturated_time[0] > 0)
    free = nr.run(robot, estimate, *gains, algorithm="ilc", **timing, **opts)
    assert np.abs(free["max_abs_error"] - ref["max_abs_error"]).max() > 1e-3  # the rate limit binds


def test_the_committed_real_arm_bench_is_a_run_of_every_variant_and_the_page_shows_it():
    """docs/results/bench_realarm.json (docs/robust.md#throughput): ``after`` and
    ``before`` have every variant at batch 1024, the bests of 3 processes; the page's ratios and its
    verdict on the 70 % guard are the file's, and so are the huge-page rows'
    (docs/performance.md): the same variants without and with the tunable."""
    import json
    from pathlib import Path

    from jilc.bench import realarm

    record = json.loads((Path(__file__).resolve().parents[1] / "docs" / "results" / "bench_realarm.json").read_text())
    after, before = record["after"]["real_arm"], record["before"]["real_arm"]
    assert record["meta"]["environment"] == "MALLOC_MMAP_THRESHOLD_=131072"  # the page names it
    for side in (record["before"], record["after"]):  # each variant's best over 3 processes
        assert len(side["processes"]) == 3
        assert side["real_arm"] == realarm.best_rows([p["real_arm"] for p in side["processes"]])
    assert [r["variant"] for r in after] == list(realarm.VARIANTS)
    assert [r["variant"] for r in before] == list(realarm.VARIANTS)
    huge = record["hugepages"]
    assert "GLIBC_TUNABLES=glibc.malloc.hugetlb=1" in huge["command"]
    assert [r["variant"] for r in huge["without"]["real_arm"]] == [r["variant"] for r in huge["with"]["real_arm"]]
    for rows in (after, before, huge["without"]["real_arm"], huge["with"]["real_arm"]):
        assert {r["batch"] for r in rows} == {1024} and rows[0]["ratio_off"] == 1.0
        for r in rows:
            assert r["ratio_off"] == pytest.approx(r["trial_steps_per_s"] / rows[0]["trial_steps_per_s"])
    page = realarm.page(record)
    by = {r["variant"]: r for r in after}
    assert page["after"]["ratio"] == by["all"]["ratio_off"] and page["before"]["ratio"] == before[-1]["ratio_off"]
    assert page["meets"] == ("meets" if by["all"]["ratio_off"] >= 0.7 else "does not meet")
    assert by["torque_limit"]["saturated_fraction"] > 0 and by["all"]["saturated_fraction"] > 0
    with_ = {r["variant"]: r["trial_steps_per_s"] for r in huge["with"]["real_arm"]}
    for r in huge["without"]["real_arm"]:
        assert page["hugepages"]["speedup"][r["variant"]] == pytest.approx(with_[r["variant"]] / r["trial_steps_per_s"])


def test_the_committed_tuning_under_limits_ran_with_them_and_its_limit_binds():
    """docs/tuning_limited.json (docs/robust.md#the-tuner): the tuning ran with the torque
    limit and the encoder's noise (its surrogate too), its verdict has set 3, the grid's best and the tuned
    set for BEA and CO, and its limit clips set 3's BEA trials on the file's model."""
    import json
    from pathlib import Path

    t = json.loads((Path(__file__).resolve().parents[1] / "docs" / "tuning_limited.json").read_text())
    arm = t["config"]["arm"]
    assert arm["sensor"] == "encoder" and arm["sensor_sigma"] > 0 and arm["torque_limit"] is not None
    measured = t["surrogate"]["measurement"]  # the surrogate measured with the encoder too
    assert measured["sensor"] == "encoder" and measured["sensor_sigma"] == arm["sensor_sigma"]
    assert {(v["set"], v["algorithm"]) for v in t["verdict"]} == {
        (s, a) for a in ("bea", "co") for s in ("set3", f"grid_{a}", "tuned")}
    robot, estimate, kw = jilc.calibrated_model()
    res = jilc.run_ilc(robot, estimate, jilc.paper_gains("set3"), "bea",
                       **{**kw, "dt": 2e-3, "max_iterations": 3, "torque_limit": arm["torque_limit"],
                          "sensor": "encoder", "sensor_sigma": arm["sensor_sigma"], "seed": arm["seed"]})
    assert np.nansum(res.saturated_time) > 0
