"""The trial-level laws (gradient, norm-optimal: engine/components/laws.py,
engine/linearised.py, engine/components/conjugate_gradient.py) and register_law,
docs/laws.md: on a short grid (T = 0.3 s, N = 10) the lifted map G = dy/du is formed
explicitly by central finite differences of the NumPy reference's trial
(jilc/bench/numpy_ref.py, no JAX), and each law's u_1 equals its textbook matrix
form: gradient u_0 + beta G^T e, norm-optimal u_0 + (w_q G^T G + w_r I)^-1 w_q G^T e,
a cut trial's restricted to the samples before j*; a law defined here, outside jilc,
runs registered beside the built-in ones."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import jilc
from jilc.bench import numpy_ref as nr
from jilc.engine.components import LearningLaw, register_law
from jilc.engine.components.laws import LAWS

I3 = np.eye(3)
GAINS = jilc.Gains(Kp=120 * I3, Kv=60 * I3, Lp=100 * I3, Lv=20 * I3)  # paper (3.8), set 1
ROBOT = jilc.paper_robot()
ESTIMATE = jilc.paper_robot(masses=(0.12, 0.4, 0.28))  # masses 20 % low
SHORT = dict(T=0.3, dt=0.03)  # N = 10: the lifted matrices are 33 x 33
N = 10
DT_EFF = 0.03
BETA, W_Q, W_R = 50.0, 1.0, 1e-3
EPS_CUT = 0.004  # BEA radius that cuts trial 0 inside the grid (asserted)


def _ref_trial(u, algorithm="ilc", eps=0.3):
    return nr.trial(ROBOT, ESTIMATE, *GAINS, u, dt_eff=DT_EFF, N=N, algorithm=algorithm, eps=eps)


@pytest.fixture(scope="module")
def lifted():
    """(G (33, 33) by central differences of the reference trial at u_0 = 0, e_0 (11, 3))."""
    h = 1e-4
    u0 = np.zeros((N + 1, 3))
    cols = []
    for k in range((N + 1) * 3):
        du = np.zeros((N + 1) * 3)
        du[k] = h
        plus, minus = _ref_trial(u0 + du.reshape(N + 1, 3)), _ref_trial(u0 - du.reshape(N + 1, 3))
        cols.append(((plus.y - minus.y) / (2 * h)).ravel())
    return np.stack(cols, axis=1), _ref_trial(u0).e


@pytest.fixture(scope="module")
def engine_u1():
    """u_1 of four runs in one batch: gradient (ilc, cut BEA), norm-optimal (ilc, cut BEA)."""
    states = []
    jilc.run_ilc(ROBOT, ESTIMATE, GAINS, ["ilc", "bea", "ilc", "bea"],
                 law=["gradient", "gradient", "norm_optimal", "norm_optimal"], eps=[0.3, EPS_CUT, 0.3, EPS_CUT],
                 beta=BETA, weight_q=W_Q, weight_r=W_R, cg_tol=1e-12, max_iterations=2,
                 checkpoint=lambda s: states.append(s["u"]), **SHORT)
    return np.moveaxis(states[0], 1, 0)[:, : N + 1]  # (runs, N + 1, n)


def _restricted(G, e, j_star):
    """G and e on the samples j < j* (inputs and outputs): a cut trial's learning problem."""
    keep = np.repeat(np.arange(N + 1) < j_star, 3)
    return G * keep[:, None] * keep[None, :], (e * (np.arange(N + 1) < j_star)[:, None]).ravel()


def test_the_finite_difference_G_is_causal(lifted):
    """y_j depends on u_0..u_{j-1} only (ZOH): G is strictly block lower triangular."""
    G, _ = lifted
    blocks = G.reshape(N + 1, 3, N + 1, 3)
    for j in range(N + 1):
        assert np.abs(blocks[j, :, j:]).max() < 1e-9
    assert np.abs(blocks[5, :, 2]).max() > 1e-4


@pytest.mark.parametrize("run, algorithm", [(0, "ilc"), (1, "bea")])
def test_gradient_update_is_u0_plus_beta_G_transpose_e(lifted, engine_u1, run, algorithm):
    G, _ = lifted
    ref = _ref_trial(np.zeros((N + 1, 3)), algorithm, 0.3 if algorithm == "ilc" else EPS_CUT)
    if algorithm == "bea":
        assert 0 < ref.j_star <= N
    Gr, e = _restricted(G, ref.e, ref.j_star)
    expected = (BETA * Gr.T @ e).reshape(N + 1, 3)
    np.testing.assert_allclose(engine_u1[run], expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    if algorithm == "bea":
        np.testing.assert_array_equal(engine_u1[run][ref.j_star:], 0.0)


@pytest.mark.parametrize("run, algorithm", [(2, "ilc"), (3, "bea")])
def test_norm_optimal_update_solves_the_normal_equations(lifted, engine_u1, run, algorithm):
    """(w_q G^T G + w_r I) du = w_q G^T e on j < j*, solved by NumPy."""
    G, _ = lifted
    ref = _ref_trial(np.zeros((N + 1, 3)), algorithm, 0.3 if algorithm == "ilc" else EPS_CUT)
    Gr, e = _restricted(G, ref.e, ref.j_star)
    keep = np.repeat(np.arange(N + 1) < ref.j_star, 3)
    A = (W_Q * Gr.T @ Gr + W_R * np.eye(len(e)))[np.ix_(keep, keep)]
    du = np.zeros(len(e))
    du[keep] = np.linalg.solve(A, W_Q * (Gr.T @ e)[keep])
    expected = du.reshape(N + 1, 3)
    np.testing.assert_allclose(engine_u1[run], expected, rtol=0, atol=1e-5 * np.abs(expected).max())


@dataclasses.dataclass(frozen=True)
class ScaledP(LearningLaw):
    """A law defined outside jilc: step_j = k e_j, k this law's own per-run parameter."""

    name: str = "scaled_p_test"

    def step(self, p, x):
        k = self.own(p)["k"]
        return [k * e for e in x.e]


def test_a_registered_law_with_its_own_parameters_runs_beside_pd():
    """run b of [scaled_p (k = 30, 10), pd] equals pd with Gamma_p = k I (iterations, u to 1e-12)."""
    register_law(ScaledP(), replace=True)
    try:
        common = dict(max_iterations=3, **SHORT)
        mixed = jilc.run_ilc(ROBOT, ESTIMATE, GAINS, ["ilc"] * 3, law=["scaled_p_test", "scaled_p_test", "pd"],
                             gamma_p=np.stack([I3, I3, 30 * I3]), law_params={"scaled_p_test": {"k": [30.0, 10.0, 0.0]}},
                             **common)
        for b, k in ((0, 30.0), (1, 10.0)):
            alone = jilc.run_ilc(ROBOT, ESTIMATE, GAINS, "ilc", law="pd", gamma_p=k * I3, **common)
            assert mixed.iterations[b] == alone.iterations[0]
            np.testing.assert_allclose(mixed.u[b], alone.u[0], rtol=0, atol=1e-12 * np.abs(alone.u[0]).max())
        np.testing.assert_allclose(mixed.u[0], mixed.u[2], rtol=0, atol=1e-12 * np.abs(mixed.u[2]).max())
    finally:
        LAWS._kinds.pop("scaled_p_test", None)


@pytest.mark.parametrize("options, message", [
    (dict(law="newton"), "law: unknown name 'newton'"),
    (dict(law="gradient", beta=-1.0), "beta: must be finite and >= 0, got -1.0"),
    (dict(law="norm_optimal", weight_q=0.0), "weight_q: must be finite and > 0, got 0.0"),
    (dict(law="norm_optimal", weight_r=-2.0), "weight_r: must be finite and > 0, got -2.0"),
    (dict(law="norm_optimal", cg_tol=0.0), "cg_tol: must be finite and > 0, got 0.0"),
    (dict(law="norm_optimal", cg_maxiter=0), "cg_maxiter: must be an integer >= 1, got 0"),
    (dict(law="pd", gamma_p=I3, q_cutoff=20.0), "q_cutoff: must be in (0, Nyquist"),
    (dict(law="pd", gamma_p=I3, law_params={"gradient": {}}), "law_params: 'gradient' is not a law of the batch"),
])
def test_bad_law_options_are_one_line_errors_naming_the_option(options, message):
    from jilc.engine.batch import prepare

    with pytest.raises(ValueError) as err:
        prepare(ROBOT, ESTIMATE, GAINS, "ilc", **SHORT, **options)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("overrides, key", [
    (["law.kinds=[newton]"], "law.kinds: unknown name 'newton'"),
    (["law.kinds=[gradient]", "law.beta=-1.0"], "law.beta: must be finite and >= 0, got -1.0"),
    (["law.kinds=[norm_optimal]", "law.weight_q=-1.0"], "law.weight_q: must be finite and > 0, got -1.0"),
    (["law.kinds=[norm_optimal]", "law.weight_r=0.0"], "law.weight_r: must be finite and > 0, got 0.0"),
    (["law.kinds=[norm_optimal]", "law.cg_tol=0.0"], "law.cg_tol: must be finite and > 0, got 0.0"),
    (["law.kinds=[norm_optimal]", "law.cg_maxiter=0"], "law.cg_maxiter: must be an integer >= 1, got 0"),
    (["law.kinds=[gradient]", "law.q_cutoff=500.0"], "law.q_cutoff: must be in (0, Nyquist"),
])
def test_bad_law_keys_are_one_line_errors_naming_the_key(overrides, key):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jilc.app import CONFIG_DIR, ConfigError, build_experiment

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("config", overrides=["sim.dt=0.05", *overrides]), resolve=True)
    with pytest.raises(ConfigError) as err:
        build_experiment(cfg)
    assert str(err.value).startswith(key) and "\n" not in str(err.value)


def test_a_trial_level_law_runs_one_trial_per_call():
    with pytest.raises(ValueError) as err:
        jilc.run_ilc(ROBOT, ESTIMATE, GAINS, "ilc", law="gradient", pipeline=2, **SHORT)
    assert str(err.value).startswith("pipeline: a trial-level law (law) runs one trial per call")


@pytest.mark.parametrize("law", ["gradient", "norm_optimal", ["pd", "gradient"]])
def test_the_planner_runs_a_trial_level_law_one_trial_per_call(law):
    """Without a checkpoint the planner would pipeline a small batch (P trials per call, where
    the trial-level step is not taken); with a trial-level law it picks one trial per call."""
    from jilc.engine.executors import Pipelined
    from jilc.engine.memory import Available
    from jilc.engine.options import RunOptions
    from jilc.engine.planner import Machine, plan
    from jilc.engine.batch import prepare

    machine = Machine(devices=1, processes=1, cpu=True, memory=Available(shared=2 ** 40))
    B = 1 if isinstance(law, str) else len(law)
    batch = prepare(ROBOT, ESTIMATE, GAINS, ["ilc"] * B, law=law, gamma_p=I3, **SHORT)
    assert not isinstance(plan(batch, RunOptions(), machine), Pipelined)
    plain = prepare(ROBOT, ESTIMATE, GAINS, ["ilc"] * B, law="pd", gamma_p=I3, **SHORT)
    assert isinstance(plan(plain, RunOptions(), machine), Pipelined)  # what the check would miss


def test_with_an_encoder_the_trial_level_laws_learn_from_the_measured_error(lifted):
    """sensor='encoder' (sigma = 1e-3 rad): u_1 = u_0 + beta G^T (q_d - y) with y the trial's
    measured positions (recorded), G the noise-free linearisation along u_0 = 0; the noise moves
    u_1 by far more than the tolerance. A norm-optimal CG stopped after 2 steps reports the
    relative residual that NumPy computes for its du on the normal equations with that e."""
    G, e0 = lifted
    q_d = _ref_trial(np.zeros((N + 1, 3))).y + e0
    states = []
    res = jilc.run_ilc(ROBOT, ESTIMATE, GAINS, ["ilc", "ilc"], law=["gradient", "norm_optimal"], beta=BETA,
                       weight_q=W_Q, weight_r=W_R, cg_tol=1e-12, cg_maxiter=2, max_iterations=2, sensor="encoder",
                       sensor_sigma=1e-3, derivative="central", seed=3, save_trajectories=1,
                       checkpoint=lambda s: states.append(s["u"]), **SHORT)
    u1 = np.moveaxis(states[0], 1, 0)[:, : N + 1]
    e = (q_d - res.traj[0, 0]).ravel()  # trial 0's measured error
    grad = (BETA * G.T @ e).reshape(N + 1, 3)
    np.testing.assert_allclose(u1[0], grad, rtol=0, atol=1e-6 * np.abs(grad).max())
    assert np.abs(grad - (BETA * G.T @ e0.ravel()).reshape(N + 1, 3)).max() > 1e-3 * np.abs(grad).max()
    assert np.isnan(res.cg_residual[0]).all()
    A, b = W_Q * G.T @ G + W_R * np.eye(G.shape[0]), W_Q * G.T @ e
    numpy_residual = np.linalg.norm(A @ u1[1].ravel() - b) / np.linalg.norm(b)
    assert 1e-4 < numpy_residual < 1  # truncated: far from cg_tol
    assert abs(res.cg_residual[1, 0] - numpy_residual) < 1e-3 * numpy_residual


@pytest.mark.parametrize("options, key", [
    (dict(noise_torque_sigma=0.1, noise_torque_cutoff=5.0), "noise_torque_sigma"),
    (dict(initial_error_sigma=1e-3), "initial_error_sigma"),
    (dict(torque_limit=50.0), "torque_limit"),
])
def test_a_trial_level_law_refuses_the_options_its_linearisation_does_not_model(options, key):
    from jilc.engine.batch import prepare

    with pytest.raises(ValueError) as err:
        prepare(ROBOT, ESTIMATE, GAINS, "ilc", law="gradient", seed=0, **SHORT, **options)
    assert str(err.value).startswith(f"{key}: a trial-level law") and "\n" not in str(err.value)
