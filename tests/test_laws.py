"""The learning laws beside the paper's (engine/components/laws.py) and the Q filter
(engine/components/q_filter.py), docs/laws.md: the PD-type update against a NumPy
computation from the NumPy reference's trial, the Q filter against scipy's
filtfilt, a batch mixing laws, stop rules and filters against each run alone, the
smooth trial with the PD law, and the one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as ss

import jilc
from jilc.bench import numpy_ref as nr
from jilc.engine.batch import prepare
from jilc.engine.components import q_filter

I3 = np.eye(3)
GAINS = jilc.Gains(Kp=120 * I3, Kv=60 * I3, Lp=100 * I3, Lv=20 * I3)  # paper (3.8), set 1
ESTIMATE = jilc.paper_robot(masses=(0.12, 0.4, 0.28))  # masses 20 % low
ROBOT = jilc.paper_robot()
GAMMA_P = np.array([[40.0, 2.0, 0.0], [1.0, 30.0, 0.5], [0.0, 3.0, 20.0]])  # dense: the general product
GAMMA_D = np.array([[4.0, 0.0, 0.2], [0.0, 3.0, 0.0], [0.1, 0.0, 2.0]])
GRID = dict(dt=1e-2)  # N = 628 samples of T = 2 pi
N = int(round(2 * math.pi / GRID["dt"]))
DT_EFF = 2 * math.pi / N


def _u_after_first_trial(algorithm, **options) -> np.ndarray:
    """u_1 of each run (B, N+1, n), from the engine's checkpoint after trial 0."""
    states = []
    algos = [algorithm] if isinstance(algorithm, str) else list(algorithm)
    jilc.run_ilc(ROBOT, ESTIMATE, GAINS, algos, max_iterations=2, checkpoint=lambda s: states.append(s["u"]),
                 **GRID, **options)
    return np.moveaxis(states[0], 1, 0)


def _pd_step(res: nr.TrialResult) -> np.ndarray:
    """Gamma_p e_j + Gamma_d e'_j of the NumPy reference's trial, zero from j* on."""
    _, qd_d, _ = nr.reference(np.arange(N + 1) * DT_EFF)
    step = res.e @ GAMMA_P.T + (qd_d - res.qd) @ GAMMA_D.T
    step[res.j_star:] = 0.0
    return step


@pytest.mark.parametrize("algorithm, eps", [("ilc", 0.3), ("bea", 0.004)])
def test_pd_update_is_u_plus_gamma_p_e_plus_gamma_d_ed_of_the_reference_trial(algorithm, eps):
    """u_1 = u_0 + Gamma_p e + Gamma_d e' on j < j* (u_0 = 0), e and e' from the NumPy
    reference's trial 0; a BEA trial cut early learns nothing from j* on."""
    u1 = _u_after_first_trial(algorithm, eps=eps, law="pd", gamma_p=GAMMA_P, gamma_d=GAMMA_D)[0]
    ref = nr.trial(ROBOT, ESTIMATE, *GAINS, np.zeros((N + 1, 3)), dt_eff=DT_EFF, N=N, algorithm=algorithm, eps=eps)
    expected = _pd_step(ref)
    if algorithm == "bea":
        assert 0 < ref.j_star < N  # the case is a cut trial
        np.testing.assert_array_equal(u1[ref.j_star:], 0.0)
    np.testing.assert_allclose(u1, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_pd_second_update_follows_the_reference_from_u1():
    """u_2 = u_1 + Gamma_p e + Gamma_d e' of trial 1 run on u_1 (NumPy reference)."""
    states = []
    jilc.run_ilc(ROBOT, ESTIMATE, GAINS, "ilc", max_iterations=3, law="pd", gamma_p=GAMMA_P, gamma_d=GAMMA_D,
                 checkpoint=lambda s: states.append(s["u"][:, 0]), **GRID)
    u1, u2 = states[0], states[1]
    ref = nr.trial(ROBOT, ESTIMATE, *GAINS, u1, dt_eff=DT_EFF, N=N, algorithm="ilc")
    expected = u1 + _pd_step(ref)
    np.testing.assert_allclose(u2, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_p_type_is_pd_with_gamma_d_zero():
    u_p = _u_after_first_trial("ilc", law="pd", gamma_p=GAMMA_P)[0]
    u_pd0 = _u_after_first_trial("ilc", law="pd", gamma_p=GAMMA_P, gamma_d=np.zeros((3, 3)))[0]
    np.testing.assert_array_equal(u_p, u_pd0)


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("cutoff", [0.7, 5.0, 40.0])
def test_q_filter_is_scipy_filtfilt_of_butter(order, cutoff):
    """The engine's zero-phase filter against scipy.signal.filtfilt(butter(order, f_c))."""
    import jax

    x = np.random.default_rng(order).normal(size=(N + 1, 3, 2)).cumsum(axis=0)
    with jax.enable_x64(True):
        qp = q_filter.params(order, np.array([cutoff, cutoff]), DT_EFF)
        y = np.asarray(q_filter.filtfilt(order, qp, jax.numpy.asarray(x)))
    b, a = ss.butter(order, cutoff, fs=1.0 / DT_EFF)
    np.testing.assert_allclose(y, ss.filtfilt(b, a, x, axis=0), rtol=0, atol=1e-10)


@pytest.mark.parametrize("order", [1, 2])
def test_the_engines_q_filter_filters_the_whole_updated_grid(order):
    """u_{k+1} = Q(u_k + step): the filtered u_1 is filtfilt of the unfiltered u_1 on all
    samples 0..N, those from j* on of a cut trial included (they change); a run of the
    batch without a cutoff is not filtered."""
    law = dict(law="pd", gamma_p=GAMMA_P, gamma_d=GAMMA_D, eps=0.004)
    raw = _u_after_first_trial(["bea", "bea"], **law)
    filtered = _u_after_first_trial(["bea", "bea"], q_cutoff=[4.0, None], q_order=order, **law)
    b, a = ss.butter(order, 4.0, fs=1.0 / DT_EFF)
    np.testing.assert_allclose(filtered[0], ss.filtfilt(b, a, raw[0], axis=0), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(filtered[1], raw[1])
    cut = int(np.flatnonzero(np.any(raw[0] != 0.0, axis=1))[-1]) + 1  # u_1 = 0 from j* on
    assert cut < N and np.abs(filtered[0, cut:]).max() > 0.0


def test_a_batch_mixing_laws_stop_rules_and_filters_equals_each_run_alone():
    """Iterations, cuts and stop times exactly, u to 1e-12, for every run of one batch of
    (BEA, CO, ilc) x (model_based, pd), with a Q filter on some runs."""
    algos = ["bea", "co", "ilc", "bea", "co"]
    laws = ["model_based", "pd", "pd", "pd", "model_based"]
    cutoffs = [None, 6.0, None, 3.0, 8.0]
    eps = np.array([0.3, 0.3, 0.3, 0.02, 0.02])
    common = dict(gamma_p=GAMMA_P, gamma_d=GAMMA_D, max_iterations=6, **GRID)
    batch = jilc.run_ilc(ROBOT, ESTIMATE, GAINS, algos, law=laws, q_cutoff=cutoffs, eps=eps, **common)
    assert batch.cut.any() and (~batch.cut).any()
    for b in range(len(algos)):
        alone = jilc.run_ilc(ROBOT, ESTIMATE, GAINS, algos[b], law=laws[b], q_cutoff=cutoffs[b], eps=eps[b],
                             **common)
        assert batch.iterations[b] == alone.iterations[0]
        k = alone.cut.shape[1]  # the batch's arrays run to its longest run's trials
        np.testing.assert_array_equal(batch.cut[b, :k], alone.cut[0])
        np.testing.assert_array_equal(batch.stop_time[b, :k], alone.stop_time[0])
        np.testing.assert_allclose(batch.u[b], alone.u[0], rtol=0, atol=1e-12 * np.abs(alone.u[0]).max())


def test_the_smooth_trial_runs_the_pd_law():
    """With a sharp stop on a run without a stop rule, the smooth trial's u_1 is the engine's."""
    import jax

    u1 = _u_after_first_trial("ilc", law="pd", gamma_p=GAMMA_P, gamma_d=GAMMA_D)
    from jilc.engine.smooth import smooth_trial

    with jax.enable_x64(True):
        batch = prepare(ROBOT, ESTIMATE, GAINS, "ilc", law="pd", gamma_p=GAMMA_P, gamma_d=GAMMA_D, **GRID)
        zeros = tuple(jax.numpy.zeros((N + 1, 1)) for _ in range(3))
        out = smooth_trial(batch.st, batch.p, zeros, 1e-6)
    u_next = np.stack([np.asarray(x)[:, 0] for x in out.u_next], axis=-1)
    np.testing.assert_allclose(u_next, u1[0], rtol=0, atol=1e-9 * np.abs(u1).max())


def test_the_default_law_compiles_model_based_alone():
    import jax

    with jax.enable_x64(True):
        st = prepare(ROBOT, ESTIMATE, GAINS, ["bea", "co"], **GRID).st
        mixed = prepare(ROBOT, ESTIMATE, GAINS, ["bea", "co"], law=["pd", "model_based"], gamma_p=GAMMA_P, **GRID)
    assert [law.name for law in st.laws] == ["model_based"] and st.q_order == 0
    assert [law.name for law in mixed.st.laws] == ["model_based", "pd"]
    np.testing.assert_array_equal(np.asarray(mixed.p.law.law), [1, 0])
    assert mixed.laws == ("pd", "model_based")


@pytest.mark.parametrize("options, message", [
    (dict(law="newton"), "law: unknown name 'newton'"),
    (dict(law=[]), "law: name at least one of"),
    (dict(law="pd"), "law: the 'pd' law needs gamma_p or gamma_d"),
    (dict(law="pd", gamma_p=np.eye(2)), "gamma_p: expected shape (3, 3) or (1, 3, 3), got (2, 2)"),
    (dict(law="pd", gamma_d=np.full((3, 3), np.nan)), "gamma_d: entries must be finite and >= 0, got nan"),
    (dict(law="pd", gamma_p=-I3), "gamma_p: entries must be finite and >= 0, got -1.0"),
    (dict(q_cutoff=0.0), "q_cutoff: must be in (0, Nyquist 1/(2 dt_eff) = 50 Hz), got 0.0"),
    (dict(q_cutoff=50.0), "q_cutoff: must be in (0, Nyquist 1/(2 dt_eff) = 50 Hz), got 50.0"),
    (dict(q_cutoff=-1.0), "q_cutoff: must be in (0, Nyquist 1/(2 dt_eff) = 50 Hz), got -1.0"),
    (dict(q_cutoff=math.inf), "q_cutoff: must be in"),
    (dict(q_cutoff=5.0, q_order=3), "q_order: must be one of [1, 2], got 3"),
    (dict(law=["pd", "model_based"], gamma_p=I3), "batch sizes do not match: [2, 3]"),
])
def test_bad_law_options_are_one_line_errors_naming_the_key(options, message):
    algos = ["bea", "co", "ilc"] if "batch sizes" in message and "law" in options else "bea"
    with pytest.raises(ValueError) as err:
        jilc.run_ilc(ROBOT, ESTIMATE, GAINS, algos, max_iterations=1, T=1.0, dt=0.01, **options)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_q_filter_runs_one_trial_per_call():
    import jax

    from jilc.engine.executors import Lockstep, Pipelined
    from jilc.engine.options import RunOptions
    from jilc.engine.planner import plan

    with jax.enable_x64(True):
        plain = prepare(ROBOT, ESTIMATE, GAINS, "bea", **GRID)
        filtered = prepare(ROBOT, ESTIMATE, GAINS, "bea", q_cutoff=5.0, **GRID)
    assert isinstance(plan(plain, RunOptions()), Pipelined)  # a small batch: pipelined by default
    assert isinstance(plan(filtered, RunOptions()), Lockstep)
    with pytest.raises(ValueError, match=r"^pipeline: the Q filter \(q_cutoff\) runs one trial per call"):
        jilc.run_ilc(ROBOT, ESTIMATE, GAINS, "bea", max_iterations=2, q_cutoff=5.0, pipeline=4, **GRID)


def _compose(overrides=()):
    """The config of ``python -m jilc OVERRIDES``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jilc.app import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return OmegaConf.to_container(compose("config", overrides=list(overrides)), resolve=True)


LAW_LABELS = ["model_based", "p", "d", "pd", "gradient", "norm_optimal", "model_based+Q", "pd+Q", "gradient+Q",
              "norm_optimal+Q"]


def test_the_laws_preset_is_ten_laws_x_three_gain_sets_x_three_rules_x_two_noise_levels_in_one_batch():
    from jilc.app import build_experiment

    cfg = _compose(["+experiment=laws"])
    exp = build_experiment(cfg)
    assert exp.batch == 180 and exp.algorithms == ("bea", "co", "ilc") * 60
    kinds = ["model_based", "pd", "pd", "pd", "gradient", "norm_optimal", "model_based", "pd", "gradient",
             "norm_optimal"]
    assert exp.kwargs["law"] == [k for k in kinds for _ in range(9)] * 2
    assert exp.gain_sets[:3] == ("set1 sensor_sigma=0.0",) * 3
    assert exp.gain_sets[9:12] == ("set1/p sensor_sigma=0.0",) * 3
    assert exp.gain_sets[-1] == "set3/norm_optimal+Q sensor_sigma=0.0001"
    Gp, Gd = np.diag(cfg["law"]["gamma_p"]), np.diag(cfg["law"]["gamma_d"])
    for b, (gp, gd) in {9: (Gp, 0 * Gd), 18: (0 * Gp, Gd), 27: (Gp, Gd)}.items():  # p, d, pd
        np.testing.assert_array_equal(exp.kwargs["gamma_p"][b], gp)
        np.testing.assert_array_equal(exp.kwargs["gamma_d"][b], gd)
    cuts = exp.kwargs["q_cutoff"]
    assert cuts[:54] == [None] * 54 and cuts[54:90] == [5.0] * 36 and cuts[90:] == cuts[:90]
    assert exp.kwargs["sensor"] == "encoder"
    np.testing.assert_array_equal(exp.kwargs["sensor_sigma"][[0, 89, 90, 179]], [[0.0] * 3] * 2 + [[1e-4] * 3] * 2)
    np.testing.assert_array_equal(exp.gains.Kp[9], exp.gains.Kp[0])  # the other laws keep each set's feedback
    default = build_experiment(_compose())
    assert default.kwargs["law"] == "model_based" and default.kwargs["q_cutoff"] is None


@pytest.mark.parametrize("overrides, key", [
    (["law.kinds=[newton]"], "law.kinds: unknown name 'newton'"),
    (["law.kinds=[]"], "law.kinds: must name at least one learning law"),
    (["law.kinds=[pd]"], "law.kinds: the 'pd' law needs gamma_p or gamma_d"),
    (["law.kinds=[pd]", "law.gamma_p=-1.0"], "law.gamma_p: entries must be finite and >= 0, got -1.0"),
    (["law.q_cutoff=0.0"], "law.q_cutoff: must be in (0, Nyquist"),
    (["law.q_cutoff=5.0", "law.q_order=4"], "law.q_order: must be one of [1, 2], got 4"),
    (["grid=kp_lp", "law.kinds=[model_based,pd]", "law.gamma_p=1.0"], "law.kinds: a grid runs one learning law"),
    (["law.kinds=[{kind: pd, gamma: 1.0}]"], "law.kinds[0].gamma: unknown key"),
    (["law.kinds=[pd,{kind: pd}]", "law.gamma_p=1.0"], "law.kinds[1]: the label 'pd' is used twice"),
    (["law.kinds=[{kind: pd, label: p, gamma_p: -1.0}]"], "law.kinds[0].gamma_p: entries must be finite"),
])
def test_bad_law_keys_are_errors_naming_the_key(overrides, key):
    from jilc.app import ConfigError, build_experiment

    with pytest.raises(ConfigError) as err:
        build_experiment(_compose(["sim.dt=0.05", *overrides]))
    assert str(err.value).startswith(key) and "\n" not in str(err.value)


def _record() -> dict:
    import json
    import pathlib

    return json.loads((pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "laws.json").read_text())


def test_the_committed_comparison_is_the_presets_batch():
    """docs/results/laws.json: the preset's 180 runs, each law x set x rule x noise once, each
    with its certificate; the norm-optimal runs (only they) report their CG residual."""
    rec = _record()
    cfg = _compose(["+experiment=laws"])
    assert rec["law"] == cfg["law"] and rec["max_iterations"] == cfg["ilc"]["max_iterations"]
    assert rec["dt"] == pytest.approx(2 * math.pi / 628)
    cells = {(r["law"], r["gain_set"], r["algorithm"], r["sigma"]) for r in rec["runs"]}
    assert cells == {(law, s, a, sig) for law in LAW_LABELS for s in ("set1", "set2", "set3")
                     for a in ("bea", "co", "ilc") for sig in (0.0, 1e-4)}
    assert all(r["certificate"] is not None for r in rec["runs"])
    assert all((r["cg_residual"] is not None) == r["law"].startswith("norm_optimal") for r in rec["runs"])




def test_what_the_laws_page_says_of_the_comparison_holds_on_its_file():
    """Only the model-based runs (with and without Q) met mu; none diverged; each noisy run met
    mu exactly when its noise-free twin did, and if not, its last error within 5 % of the twin's; the P, D and
    PD runs without Q have rho = 1; the norm-optimal CG was truncated (residual > cg_tol)."""
    rec = _record()
    runs = rec["runs"]
    assert {r["law"] for r in runs if r["converged"]} == {"model_based", "model_based+Q"}
    assert not any(r["diverged"] for r in runs)
    twin = {(r["law"], r["gain_set"], r["algorithm"]): r for r in runs if r["sigma"] == 0}
    noisy = [r for r in runs if r["sigma"] == 1e-4]
    assert len(noisy) == len(twin) == 90
    for r in noisy:
        t = twin[(r["law"], r["gain_set"], r["algorithm"])]
        assert r["converged"] == t["converged"]
        if not t["converged"]:
            assert abs(r["final_error"] - t["final_error"]) <= 0.05 * t["final_error"]
    for r in runs:
        if r["law"] in ("p", "d", "pd"):
            assert r["certificate"]["rho"] == 1.0 and r["certificate"]["rho_method"] == "blocks"
    res = [r["cg_residual"] for r in runs if r["cg_residual"] is not None]
    assert min(res) > rec["law"]["cg_tol"]


def test_the_job_certifies_each_distinct_run_of_the_preset_once():
    """output.certify groups the preset's 180 runs by what the certificate reads (gains, law and
    its per-run options; not the stop rule or the noise): 30 groups, one per law and gain set."""
    from jilc.app import build_experiment
    from jilc.app.job import _distinct_runs

    exp = build_experiment(_compose(["+experiment=laws"]))
    kw = {k: exp.kwargs[k] for k in ("law", "gamma_p", "gamma_d", "q_cutoff", "beta", "weight_q", "weight_r")}
    first, which = _distinct_runs(exp, kw)
    assert len(first) == 30 and len(which) == 180
    for b, g in enumerate(which):
        a = first[g]
        assert exp.gain_sets[a].split()[0] == exp.gain_sets[b].split()[0]  # the same set/law label
        assert kw["law"][a] == kw["law"][b] and kw["q_cutoff"][a] == kw["q_cutoff"][b]
    assert len({exp.gain_sets[a].split()[0] for a in first}) == 30
