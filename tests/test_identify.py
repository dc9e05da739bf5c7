"""Identification of the learning operator (docs/model.md#11-identification-of-the-learning-operator).

The regressor is checked against Pinocchio's ``computeJointTorqueRegressor`` and against
jilc's own Newton-Euler form; the fit against the true torques and A(q) of random chains
on held-out states; the re-simulated trial samples against the engine's recorded
positions and the inverse dynamics; the switch against a run that never switches; and
the committed preset conf/estimate/identified.yaml against the rho of docs/tuning.md.
"""

from __future__ import annotations

import re
from pathlib import Path

import jax
import numpy as np
import pytest

import jilc
from jilc.identify import fit as fit_module
from jilc.identify import run_with_identification, trial_samples, window
from jilc.model.regressor import inertial_parameters, inverse_dynamics, regressor, robot_with_parameters
from tests.helpers import friction_torque, pinocchio_model, random_robot

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-10  # regressor vs Pinocchio, per state relative to max(1, max |entry|)
PREDICT_RTOL = 1e-8  # the bar: held-out torques of the identified model, relative
CHAINS = [(0, 2), (1, 3), (2, 4)]  # (seed, n) of tests.helpers.random_robot
S = 40  # samples of every fit of n = 3 (one shape: one compilation of the regressor for all)


def _states(seed: int, n: int, count: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-2 * np.pi, 2 * np.pi, (count, n)), rng.normal(0, 2, (count, n)),
            rng.normal(0, 5, (count, n)))


def _rel(ours, ref) -> float:
    ours, ref = np.asarray(ours).reshape(len(ref), -1), np.asarray(ref).reshape(len(ref), -1)
    return float(np.max(np.abs(ours - ref).max(axis=1) / np.maximum(1.0, np.abs(ref).max(axis=1))))


# ------------------------------------------------------------------------- the regressor

@pytest.mark.parametrize("seed,n", CHAINS + [("paper", 3)])
def test_regressor_equals_pinocchio_computeJointTorqueRegressor(seed, n):
    pin = pytest.importorskip("pinocchio")
    robot = jilc.paper_robot() if seed == "paper" else random_robot(seed, n)
    q, qd, qdd = _states(7, n, 25)
    Y = np.asarray(regressor(robot, q, qd, qdd))
    model = pinocchio_model(robot)
    data = model.createData()
    ref = np.stack([pin.computeJointTorqueRegressor(model, data, q[s], qd[s], qdd[s]).copy() for s in range(len(q))])
    assert Y.shape == ref.shape == (len(q), n, 10 * n)
    assert _rel(Y, ref) <= RTOL
    # the parameters, in Pinocchio's order and frame
    params = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, n + 1)])
    np.testing.assert_allclose(inertial_parameters(robot).ravel(), params, rtol=0, atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("seed,n", CHAINS)
def test_parametrised_inverse_dynamics_equals_the_rnea_and_friction_columns(seed, n):
    robot = random_robot(seed, n)
    q, qd, qdd = _states(3, n, 25)
    with jax.enable_x64(True):
        ref = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd))  # COM form, jilc.model.dynamics
        pi = inertial_parameters(robot)
        assert _rel(inverse_dynamics(robot, pi, q, qd, qdd), ref) <= RTOL
        Y = np.asarray(regressor(robot, q, qd, qdd, friction=True))
    theta = np.concatenate([pi.ravel(), robot.viscous, robot.coulomb])
    assert _rel(Y @ theta, ref) <= RTOL
    assert _rel(Y[..., : 10 * n] @ pi.ravel() + friction_torque(robot, qd), ref) <= RTOL
    back = robot_with_parameters(robot, pi)  # the round trip to masses, COMs, COM inertias
    for f in ("masses", "coms", "inertias"):
        np.testing.assert_allclose(getattr(back, f), getattr(robot, f), rtol=1e-12, atol=1e-15)


# ------------------------------------------------------------------------- the fit

def _prior(robot):
    """A physical estimate with different parameters: per-link errors of 20-50 %."""
    n = robot.n
    return jilc.with_link_errors(robot, np.linspace(1.5, 0.7, n), np.linspace(0.8, 1.2, n), np.linspace(1.3, 0.8, n))


@pytest.mark.slow
@pytest.mark.parametrize("seed,n,friction", [(1, 3, False), (2, 3, True)])
def test_noise_free_fit_predicts_held_out_torques_and_A(seed, n, friction):
    robot = random_robot(seed, n)
    prior = _prior(robot)
    if friction:
        prior = prior._replace(viscous=2.0 * robot.viscous, coulomb=0.5 * robot.coulomb)
    q, qd, qdd = _states(11, n, S)
    with jax.enable_x64(True):
        tau = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd))
        res = jilc.identify(prior, q, qd, qdd, tau, friction=friction)
        assert res.structural_rank < 10 * n + (2 * n if friction else 0)  # unidentifiable combinations exist
        assert res.rank == res.structural_rank and not res.projected
        qh, qdh, qddh = _states(12, n, 40)  # held-out states
        theta = np.concatenate([res.parameters.ravel()] + ([res.friction] if friction else []))
        Y = np.asarray(regressor(robot, qh, qdh, qddh, friction=friction))
        predicted = Y @ theta + (0.0 if friction else friction_torque(prior, qdh))
        true = np.asarray(jilc.inverse_dynamics(robot, qh, qdh, qddh))
        assert _rel(predicted, true) <= PREDICT_RTOL
        assert _rel(jilc.inverse_dynamics(res.estimate, qh, qdh, qddh), true) <= PREDICT_RTOL
        assert _rel(jilc.mass_matrix(res.estimate, qh), jilc.mass_matrix(robot, qh)) <= PREDICT_RTOL
    print(f"\nn={n}: rank {res.rank} of {10 * n} parameters")


@pytest.mark.slow
def test_repetitive_torque_offset_is_eliminated_by_groups():
    """Samples of one group share an unknown torque (a repetitive disturbance): the
    grouped fit is exact, the plain one is not."""
    robot = random_robot(1, 3)
    q, qd, qdd = _states(5, 3, S)
    groups = np.arange(S) % (S // 4)  # S / 4 times, 4 trials each
    offset = np.random.default_rng(0).normal(0, 0.5, (S // 4, 3))[groups]
    with jax.enable_x64(True):
        tau = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd)) - offset
        grouped = jilc.identify(_prior(robot), q, qd, qdd, tau, groups=groups)
        plain = jilc.identify(_prior(robot), q, qd, qdd, tau)
        qh, qdh, qddh = _states(6, 3, 30)
        true = np.asarray(jilc.inverse_dynamics(robot, qh, qdh, qddh))
        assert _rel(jilc.inverse_dynamics(grouped.estimate, qh, qdh, qddh), true) <= PREDICT_RTOL
        assert _rel(jilc.inverse_dynamics(plain.estimate, qh, qdh, qddh), true) > 1e-3


@pytest.mark.slow
def test_noise_option_is_seeded_and_enters_the_residual():
    robot = random_robot(1, 3)
    q, qd, qdd = _states(5, 3, S)
    with jax.enable_x64(True):
        tau = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd))
        a = jilc.identify(_prior(robot), q, qd, qdd, tau, noise=0.01, seed=3)
        b = jilc.identify(_prior(robot), q, qd, qdd, tau, noise=0.01, seed=3)
        c = jilc.identify(_prior(robot), q, qd, qdd, tau, noise=0.01, seed=4)
    np.testing.assert_array_equal(a.parameters, b.parameters)
    assert not np.array_equal(a.parameters, c.parameters)
    dof = (S * 3 - a.rank) / (S * 3)  # the residual of Gaussian noise: sigma sqrt(dof)
    assert a.residual_rms == pytest.approx(0.01 * np.sqrt(dof), rel=0.25)  # 3 S - 15 numbers: ~7 % spread


@pytest.mark.slow
def test_rank_deficient_window_is_refused_in_one_line_naming_samples():
    robot = random_robot(1, 3)
    q, qd, qdd = _states(5, 3, 2)  # 6 equations for 15+ combinations
    tau = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd))
    with pytest.raises(ValueError, match=r"^samples: the regressor of 2 samples has rank 6, below the \d+ ") as err:
        jilc.identify(_prior(robot), q, qd, qdd, tau)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=r"^noise: must be finite and >= 0, got -1"):
        jilc.identify(_prior(robot), q, qd, qdd, tau, noise=-1)


@pytest.mark.slow
def test_unphysical_fit_is_replaced_by_a_physical_one():
    """Noise large enough to make the least-squares bodies unphysical: the estimate is a
    robot the engine accepts, and fits the data nearly as well."""
    robot = random_robot(1, 3)
    q, qd, qdd = _states(5, 3, S)
    with jax.enable_x64(True):
        tau = np.asarray(jilc.inverse_dynamics(robot, q, qd, qdd))
        res = jilc.identify(_prior(robot), q, qd, qdd, tau, noise=2.0, seed=1)
    assert res.projected
    jilc.validate_robot(res.estimate)
    J = fit_module.pseudo_inertia(res.parameters)
    assert np.linalg.eigvalsh(J).min() > 0


def test_jilc_identify_is_callable_and_a_package():
    import jilc.identify.fit as by_path

    assert callable(jilc.identify) and by_path.identify.__doc__ == type(jilc.identify).__call__.__doc__


# ------------------------------------------------------------------------- trial data and the switch

SHORT = dict(dt=2e-2, T=2.0, max_iterations=6, eps=0.3, mu=0.05)  # a small case: 100 samples a trial


def _batch():
    robot, estimate, kw = jilc.calibrated_model()
    gains = jilc.stack_gains([jilc.paper_gains("set1")] * 2)
    return robot, estimate, gains, ["bea", "co"], kw


@pytest.mark.slow
@pytest.mark.parametrize("placement", ["acceleration"])
def test_trial_samples_reproduce_the_engine_and_the_torques(placement):
    robot, estimate, gains, algos, kw = _batch()
    kw = dict(kw, disturbance_placement=placement)
    us = []
    res = jilc.run_ilc(robot, estimate, gains, algos, save_trajectories=1, checkpoint=lambda s: us.append(s["u"]),
                       **SHORT, **kw)
    U = np.stack([np.zeros_like(us[0])] + us[:-1])  # u_k of trial k: (K, N+1, B, n)
    K = res.traj.shape[1]
    pairs = [(b, k) for b in range(2) for k in range(K)  # the trials that ran and did not diverge
             if np.isfinite(res.stop_time[b, k]) and not (res.diverged[b] and res.iterations[b] == k)]
    s = trial_samples(robot, estimate, jilc.Gains(*[x[[b for b, _ in pairs]] for x in gains]),
                      np.stack([U[k, :, b] for b, k in pairs]), dt_eff=res.dt, placement=placement,
                      disturbance_scale=kw["disturbance_scale"])
    N = res.q.shape[1] - 1
    for p, (b, k) in enumerate(pairs):
        j_star = int(round(res.stop_time[b, k] / res.dt)) if res.cut[b, k] else N + 1
        assert np.abs(s.q[p, :j_star] - res.traj[b, k, :j_star]).max() <= 1e-12  # the engine's measured output
    # Without a disturbance the samples satisfy the true inverse dynamics exactly.
    off = trial_samples(robot, estimate, jilc.Gains(*[x[0] for x in gains]), U[:2, :, 0], dt_eff=res.dt,
                        placement=placement, disturbance_scale=0.0)
    with jax.enable_x64(True):
        assert _rel(off.tau.reshape(-1, 3), jilc.inverse_dynamics(robot, off.q, off.qd, off.qdd).reshape(-1, 3)) \
            <= 1e-10
    data, j = window(off, np.array([5, 7]))
    assert data.q.shape == (12, 3) and j.tolist() == list(range(5)) + list(range(7))


@pytest.mark.slow
def test_switch_without_disturbance_identifies_A_and_keeps_the_first_trials():
    robot, estimate, gains, algos, kw = _batch()
    kw = dict(kw, disturbance_scale=0.0)
    res = run_with_identification(robot, estimate, gains, algos, trials=2, rho_kwargs=dict(grid=5, refine=1, steps=10),
                                  **SHORT, **kw)
    assert res.rho_before > 0.1 and res.rho_after < 1e-8  # the coarse grid's rho: a lower bound
    with jax.enable_x64(True):
        q = np.random.default_rng(0).uniform(-np.pi, np.pi, (50, 3))
        assert _rel(jilc.mass_matrix(res.identification.estimate, q), jilc.mass_matrix(robot, q)) <= PREDICT_RTOL
    w, s = res.without, res.switched
    np.testing.assert_array_equal(w.max_abs_error[:, :2], s.max_abs_error[:, :2])  # trials 0, 1: Ahat_0
    assert not np.array_equal(w.max_abs_error[:, 2], s.max_abs_error[:, 2])  # trial 2: Ahat_1
    with pytest.raises(ValueError, match=r"^trials: every run finished within 50"):
        run_with_identification(robot, estimate, gains, algos, trials=50, rho=False, **SHORT, **kw)
    with pytest.raises(ValueError, match=r"^trials: must be an integer >= 1, got 0"):
        run_with_identification(robot, estimate, gains, algos, trials=0, **SHORT, **kw)


# ------------------------------------------------------------------------- the preset and its page

def _compose(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="config", overrides=overrides), resolve=True)


@pytest.mark.slow
def test_identified_preset_composes_runs_and_has_the_readme_rho():
    from jilc.app.experiment import build_experiment

    exp = build_experiment(_compose(["estimate=identified"]))
    text = (ROOT / "conf/estimate/identified.yaml").read_text()
    np.testing.assert_array_equal(exp.estimate.masses, [float(x) for x in
                                                        re.search(r"masses: \[(.*)\]", text).group(1).split(",")])
    np.testing.assert_array_equal(exp.estimate.axes, exp.robot.axes)
    rho = jilc.contraction_factor(exp.robot, exp.estimate, grid=9, refine=2, steps=20)  # ~1e-13 everywhere
    page = (ROOT / "docs" / "tuning.md").read_text()  # renders the run that wrote the preset
    assert "| `estimate=identified` | ρ = {{ identification.disturbance_off.rho_after:.1e }}" in page
    import json

    shown = json.loads((ROOT / "docs" / "results" / "identification" / "disturbance_off.json").read_text())["rho_after"]
    assert shown == pytest.approx(rho, rel=0.05, abs=1e-12) and rho < 1e-12
    res = jilc.run_ilc(exp.robot, exp.estimate, jilc.paper_gains("set1"), "co",
                       **{**exp.kwargs, **SHORT})
    assert res.trials[0] >= 1 and not res.diverged[0]


def test_explicit_estimate_parameters_are_checked_by_key():
    from jilc.app.errors import ConfigError
    from jilc.app.experiment import build_experiment

    with pytest.raises(ConfigError, match=r"^estimate\.masses\[1\]: must be > 0, got -0\.5"):
        build_experiment(_compose(["estimate=identified", "estimate.masses=[0.2,-0.5,0.3]"]))
    with pytest.raises(ConfigError, match=r"^estimate\.coms: must be given with estimate\.masses"):
        build_experiment(_compose(["estimate.masses=[0.2,0.5,0.3]"]))


@pytest.mark.slow
def test_cli_rank_deficient_window_names_identify_trials(tmp_path, capsys):
    """The job of ``python -m jilc.identify`` (in process: its Hydra entry prints this
    ConfigError as ``error: ...`` with exit status 2, as ``python -m jilc`` does)."""
    from jilc.app.errors import ConfigError
    from jilc.app.identification.cli import run_identification

    cfg = _compose(["sim.T=0.05", "sim.dt=0.01", "gain_sets=[set1]", "algorithms=[co]", "output.rho=false",
                    "ilc.max_iterations=3"])
    with pytest.raises(ConfigError) as err:
        run_identification({**cfg, "identify": {"trials": 1}}, tmp_path)
    assert re.fullmatch(r"identify\.trials: the regressor of \d+ samples has rank \d+, below the 15 "
                        r"identifiable parameter combinations; give more samples \(more trials or longer ones\)",
                        str(err.value)), str(err.value)
    with pytest.raises(ConfigError, match=r"^identify\.noise: must be finite and >= 0, got -1"):
        run_identification({**cfg, "identify": {"trials": 1, "noise": -1}}, tmp_path)
    assert not list(tmp_path.iterdir())  # nothing written
