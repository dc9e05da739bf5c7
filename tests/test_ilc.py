"""The batched engine against hand-checkable cases, single runs and the NumPy reference."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.engine.batch import pad_samples, prepare
from jilc.engine.iteration import batched_iteration as _iteration
from jilc.engine.iteration import compile_count
from jilc.bench import numpy_ref as nr
from tests.helpers import random_robot

DT = 1e-2  # coarse grid: N = 628 samples, fast enough for CI
N = int(round(2 * math.pi / DT))
BATCH_RTOL = 1e-12  # vmapped batch vs a loop of single runs
REF_RTOL = 1e-9  # JAX engine vs the plain NumPy reference

ROBOT = jilc.paper_robot()
ESTIMATE = jilc.paper_estimate()
SET1 = jilc.paper_gains("set1")


def _single(algorithm, gains=SET1, **kw):
    kw.setdefault("dt", DT)
    return jilc.run_ilc(ROBOT, ESTIMATE, gains, algorithm, **kw)


# --- stop rules on hand-made cases ---------------------------------------------------


def test_bea_tiny_eps_cuts_at_sample_one():
    """e(0) = 0 < eps, but any error at t_1 exceeds eps = 1e-12: j* = 1, only sample 0
    is learned, and the state stays at x_1."""
    res = _single("bea", eps=1e-12, max_iterations=2)
    assert res.cut[0, 0] and res.stop_time[0, 0] == pytest.approx(res.dt, rel=1e-15)
    assert np.any(res.u[0, 0] != 0.0)  # u_1(t_0) learned
    np.testing.assert_array_equal(res.u[0, 1:], 0.0)  # u_1 = u_0 on every sample j >= j* = 1
    np.testing.assert_array_equal(res.q[0, 1:], np.broadcast_to(res.q[0, 1], res.q[0, 1:].shape))


def test_co_box_hugging_the_start_cuts_at_sample_one_on_lowest_joint():
    """q(0) = q_d(0) = (0, 2, 0.8) lies inside a box whose upper bound on joint 1 and
    lower bound on joint 3 are 1e-9 away from it. In the first sample q1 rises by about
    4 dt = 0.04 (q1' = 4) and q3 falls by about 1.6 dt^2 = 1.6e-4, so j* = 1 and the
    stop joint is the lowest index outside, joint 1 (0-based 0)."""
    q_min = np.array([-5.0, -5.0, 0.8 - 1e-9])
    q_max = np.array([1e-9, 5.0, 5.0])
    res = _single("co", bounds=(q_min, q_max), max_iterations=1)
    assert res.cut[0, 0] and res.stop_time[0, 0] == pytest.approx(res.dt, rel=1e-15)
    assert res.q[0, 1, 0] >= q_max[0] and res.q[0, 1, 2] <= q_min[2]
    assert res.stop_joint[0, 0] == 0
    # without the bound on joint 1, joint 3 is the cause
    res3 = _single("co", bounds=(q_min, np.array([5.0, 5.0, 5.0])), max_iterations=1)
    assert res3.stop_time[0, 0] == pytest.approx(res.dt, rel=1e-15) and res3.stop_joint[0, 0] == 2


def test_huge_eps_and_box_never_cut():
    res = _single(["bea", "co"], eps=1e9, max_iterations=1)
    assert not res.cut.any()
    np.testing.assert_allclose(res.stop_time, 2 * math.pi)
    np.testing.assert_array_equal(res.stop_joint, -1)


@pytest.mark.parametrize("algorithm", ["bea", "co"])
def test_push_at_known_sample_sets_j_star_and_freezes_learning(algorithm):
    """A 1e3 N m feed-forward pulse on joint 3 at sample j0 throws the arm out of any
    constraint by the next sample: j* = j0 + 1 and joint 3 is the cause."""
    j0 = 50
    n = 3
    u = np.zeros((N + 1, n))
    u[j0, 2] = 1e3
    out = _trial_from(algorithm, u)
    assert int(out["j_star"][0]) == j0 + 1
    assert int(out["stop_joint"][0]) == 2
    u_next = out["u_next"]
    # u unchanged at and after j*, changed before it (learning only uses j < j*).
    np.testing.assert_array_equal(u_next[j0 + 1:], u[j0 + 1:])
    assert np.all(np.any(u_next[1:j0 + 1] != u[1:j0 + 1], axis=1))
    # and the NumPy reference agrees on the stop and the update
    ref = nr.trial(ROBOT, ESTIMATE, *SET1, u, dt_eff=2 * math.pi / N, N=N, algorithm=algorithm)
    assert ref.j_star == j0 + 1 and ref.stop_joint == 2
    np.testing.assert_allclose(u_next, ref.u_next, rtol=REF_RTOL, atol=REF_RTOL * np.abs(ref.u_next).max())


def _trial_from(algorithm, u):
    """One trial of the jitted engine from a given feed-forward (internal API)."""
    import jax.numpy as jnp

    res_p, st = _params_and_static([algorithm])
    u_t = pad_samples(st, [u[:, i:i + 1] for i in range(3)])
    u_next, stats, goal, q = _iteration(st, res_p, u_t, jnp.ones((1,), bool), False, record=True)
    return dict(
        j_star=np.asarray(stats.j_star), stop_joint=np.asarray(stats.stop_joint),
        u_next=np.stack([np.asarray(x)[: st.N + 1, 0] for x in u_next], axis=-1),
    )


def _params_and_static(algorithms, gains=SET1, eps=0.3):
    """The engine's internal batch, built the way run_ilc builds it."""
    batch = prepare(ROBOT, ESTIMATE, gains, list(algorithms), dt=DT, eps=eps)
    return batch.p, batch.st


# --- JAX engine == NumPy reference --------------------------------------------------


@pytest.mark.parametrize("algorithm", ["bea", "co", "ilc"])
def test_first_three_iterations_match_numpy_reference(algorithm):
    res = _single(algorithm, max_iterations=3, mu=1e-12)
    ref = nr.run(ROBOT, ESTIMATE, *SET1, dt=DT, algorithm=algorithm, max_iterations=3, mu=1e-12)
    assert res.trials[0] == 3
    np.testing.assert_array_equal(np.round(res.stop_time[0] / res.dt).astype(int),
                                  np.minimum(ref["j_star"], N))
    np.testing.assert_array_equal(res.cut[0], ref["cut"])
    np.testing.assert_array_equal(res.stop_joint[0], ref["stop_joint"])
    np.testing.assert_allclose(res.max_abs_error[0], ref["max_abs_error"], rtol=REF_RTOL)
    np.testing.assert_allclose(res.error_norm_max[0], ref["error_norm_max"], rtol=REF_RTOL)
    # u of the last (third) trial = u_2, after two learning updates
    u_ref = ref["u_last"]
    scale = np.abs(u_ref).max()
    np.testing.assert_allclose(res.u[0], u_ref, rtol=0, atol=REF_RTOL * scale)


@pytest.mark.parametrize("substeps", [2, 3])  # 2: written out; 3: the fori_loop over substeps
def test_substeps_match_numpy_reference(substeps):
    res = _single("bea", max_iterations=2, mu=1e-12, substeps=substeps)
    ref = nr.run(ROBOT, ESTIMATE, *SET1, dt=DT, substeps=substeps, algorithm="bea", max_iterations=2,
                 mu=1e-12)
    np.testing.assert_array_equal(res.cut[0], ref["cut"])
    np.testing.assert_allclose(res.max_abs_error[0], ref["max_abs_error"], rtol=REF_RTOL)
    scale = np.abs(ref["u_last"]).max()
    np.testing.assert_allclose(res.u[0], ref["u_last"], rtol=0, atol=REF_RTOL * scale)
    # and the substeps make a difference that the comparison can see
    one = _single("bea", max_iterations=2, mu=1e-12)
    assert np.abs(one.max_abs_error[0] - res.max_abs_error[0]).max() > 1e3 * REF_RTOL * np.abs(
        res.max_abs_error[0]).max()


# A run that meets the goal: the exact estimate (Ahat = A, rho = 0) with gain set 3 on
# a coarse grid, eps = 1 and mu = 0.05. Measured: BEA meets the goal in trial 6 after
# 3 cut trials, CO in trial 6 after 1, and no goal decision is near a tie (the max
# errors of the last two trials are 0.117 / 0.047 (BEA) and 0.055 / 0.028 (CO)).
CONVERGING = dict(dt=2e-2, eps=1.0, mu=0.05, max_iterations=12)
EXACT = jilc.paper_estimate(mass_scale=(1.0, 1.0, 1.0))
SET3 = jilc.paper_gains("set3")


@pytest.fixture(scope="module")
def converging_engine():
    return jilc.run_ilc(ROBOT, EXACT, SET3, ["bea", "co"], **CONVERGING)


@pytest.mark.parametrize("b,algorithm", [(0, "bea"), (1, "co")])
def test_converging_run_matches_numpy_reference(converging_engine, b, algorithm):
    """Convergence, the iteration count, the cut pattern and u and q of the goal trial
    of a run that meets the goal, against the reference's own run."""
    res = converging_engine
    ref = nr.run(ROBOT, EXACT, *SET3, algorithm=algorithm, **CONVERGING)
    assert ref["converged"] and not ref["diverged"]
    assert ref["iterations"] < CONVERGING["max_iterations"] - 1  # met the goal, not ran out
    assert res.converged[b] and not res.diverged[b]
    assert res.iterations[b] == ref["iterations"]
    K = ref["trials_run"]
    assert res.trials[b] == K
    assert ref["cut"].any() and not ref["cut"][-1]  # a cut trial is learned past
    np.testing.assert_array_equal(res.cut[b, :K], ref["cut"])
    np.testing.assert_array_equal(res.stop_joint[b, :K], ref["stop_joint"])
    np.testing.assert_array_equal(np.round(res.stop_time[b, :K] / res.dt).astype(int),
                                  np.minimum(ref["j_star"], ref["N"]))
    np.testing.assert_allclose(res.max_abs_error[b, :K], ref["max_abs_error"], rtol=REF_RTOL)
    # u of the goal trial (the paper's optimal feed-forward) and its positions
    u_goal = ref["u_last"]
    scale = np.abs(u_goal).max()
    np.testing.assert_allclose(res.u[b], u_goal, rtol=0, atol=REF_RTOL * scale)
    q_goal = ref["trials"][-1].q
    np.testing.assert_allclose(res.q[b], q_goal, rtol=0, atol=REF_RTOL * np.abs(q_goal).max())
    # the comparison tells the goal trial's u from the one before it
    u_before = ref["trials"][-3].u_next if K >= 3 else np.zeros_like(u_goal)
    assert np.abs(u_before - u_goal).max() > 1e3 * REF_RTOL * scale


# --- batch == loop of single runs -----------------------------------------------------


def test_batch_equals_loop_of_single_runs():
    sets = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
    gains = jilc.stack_gains([sets[0], sets[1], sets[2], sets[0], sets[2]])
    algos = ["bea", "co", "bea", "ilc", "co"]
    eps = np.array([0.3, 0.3, 0.25, 0.3, 0.35])
    scale = np.array([1.0, 0.5, 1.0, 1.0, 0.0])
    kw = dict(dt=DT, max_iterations=6)
    batch = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, eps=eps, disturbance_scale=scale, **kw)
    for b in range(len(algos)):
        g = jilc.Gains(*[x[b] for x in gains])
        one = jilc.run_ilc(ROBOT, ESTIMATE, g, algos[b], eps=eps[b], disturbance_scale=scale[b], **kw)
        assert batch.iterations[b] == one.iterations[0]
        assert batch.converged[b] == one.converged[0]
        K = one.trials[0]
        np.testing.assert_array_equal(batch.cut[b, :K], one.cut[0, :K])
        np.testing.assert_array_equal(batch.stop_joint[b, :K], one.stop_joint[0, :K])
        np.testing.assert_allclose(batch.stop_time[b, :K], one.stop_time[0, :K], rtol=BATCH_RTOL)
        np.testing.assert_allclose(batch.max_abs_error[b, :K], one.max_abs_error[0, :K], rtol=BATCH_RTOL)
        np.testing.assert_allclose(batch.u[b], one.u[0], rtol=BATCH_RTOL, atol=1e-12)
        np.testing.assert_allclose(batch.q[b], one.q[0], rtol=BATCH_RTOL, atol=1e-12)


# --- compilation ---------------------------------------------------------------------


def test_no_recompilation_across_iterations_or_gain_changes():
    _single(["bea", "co"], max_iterations=3)  # warm: compiles the step and the record pass
    before = compile_count()
    g = jilc.paper_gains("set2")
    _single(["bea", "co"], gains=g, max_iterations=4, eps=0.25, mu=0.004, disturbance_scale=0.5)
    assert compile_count() == before
    # positive control: a new grid (N fixes shapes) is a new program, and the count sees
    # it (dt = 1.5 DT, N = 419, is used by no other test, so it cannot be cached already)
    _single(["bea", "co"], max_iterations=2, dt=1.5 * DT)
    assert compile_count() > before


# --- divergence -----------------------------------------------------------------------


def test_unconstrained_blow_up_is_reported_diverged_without_nans_elsewhere():
    """Learning gains 100x too large make plain ILC blow up within two trials."""
    bad = jilc.Gains(SET1.Kp, SET1.Kv, 1e4 * np.eye(3), 1e3 * np.eye(3))
    gains = jilc.stack_gains([bad, SET1])
    kw = dict(dt=DT, max_iterations=8, divergence_guard=1e3)
    res = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["ilc", "co"], **kw)
    assert res.diverged.tolist() == [True, False]
    assert not res.converged[0] and res.iterations[0] < 7
    k = res.iterations[0]
    assert np.all(np.isfinite(res.max_abs_error[0, : k + 1]))
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.q))
    # the CO run of the same batch is unaffected: the same as alone
    alone = jilc.run_ilc(ROBOT, ESTIMATE, SET1, "co", **kw)
    np.testing.assert_allclose(res.max_abs_error[1], alone.max_abs_error[0], rtol=BATCH_RTOL)
    np.testing.assert_allclose(res.u[1], alone.u[0], rtol=BATCH_RTOL, atol=1e-12)


# --- checkpoints and resume -----------------------------------------------------------


def test_resume_from_checkpoint_equals_uninterrupted_run():
    gains = jilc.stack_gains([SET1, jilc.paper_gains("set3")])
    kw = dict(dt=DT, max_iterations=7, save_trajectories=50)
    states = []

    def keep(state):
        states.append({k: np.copy(v) for k, v in state.items()})

    full = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co"], checkpoint=keep, **kw)
    assert [s["next_k"] for s in states] == list(range(1, full.trials.max() + 1))
    resumed = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co"], resume_from=states[2], **kw)
    for field in ("iterations", "converged", "diverged", "stop_time", "cut", "stop_joint",
                  "max_abs_error", "error_norm_max", "u", "q", "traj"):
        np.testing.assert_array_equal(getattr(resumed, field), getattr(full, field), err_msg=field)
    with pytest.raises(ValueError, match="resume_from.u"):
        jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co"], resume_from=states[2], **dict(kw, dt=0.05))


def test_last_trial_positions_rerun_equal_the_recorded_ones():
    """Without saved trajectories, q of the last trial comes from one measuring rerun
    (learn=False, u donated); it must equal what recording every trial gives."""
    gains = jilc.stack_gains([SET1, jilc.paper_gains("set2"), SET1])
    kw = dict(dt=DT, max_iterations=6)
    # one trial per call in both (saved trajectories imply it; a pipelined call is
    # compiled apart and rounds differently, tests/test_pipeline.py)
    rerun = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co", "ilc"], pipeline=1, **kw)
    recorded = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co", "ilc"], save_trajectories=1, **kw)
    np.testing.assert_array_equal(rerun.q, recorded.q)
    np.testing.assert_array_equal(rerun.u, recorded.u)
    assert rerun.q.flags.c_contiguous and rerun.u.flags.c_contiguous


def test_resume_without_saved_trajectories():
    kw = dict(dt=DT, max_iterations=5)
    states = []
    full = jilc.run_ilc(ROBOT, ESTIMATE, SET1, ["bea", "co"], checkpoint=lambda s: states.append(
        {k: np.copy(v) for k, v in s.items()}), **kw)
    assert "q_last" not in states[0] and states[0]["u"].shape == (full.t.size, 2, 3)
    # one trial per call, as with the checkpoint callback (test_pipeline.py resumes pipelined runs)
    resumed = jilc.run_ilc(ROBOT, ESTIMATE, SET1, ["bea", "co"], resume_from=states[1], pipeline=1, **kw)
    for field in ("iterations", "max_abs_error", "u", "q"):
        np.testing.assert_array_equal(getattr(resumed, field), getattr(full, field), err_msg=field)


@pytest.mark.slow
def test_every_trial_records_its_positions_as_the_rerun_measures_them(monkeypatch):
    """One trial per call on a small grid: each trial records its runs' positions, so a
    run compiles one program; above RECORD_GRID_BYTES the loop measures the last trials
    by a rerun instead (two programs). Runs that end at different trials, and a resume
    from a checkpoint where some are already over (their positions come from the rerun),
    give the same results bit for bit either way."""
    from jilc.engine import memory

    gains = jilc.stack_gains([jilc.paper_gains(s) for s in ("set1", "set2", "set3") for _ in range(2)])
    # 6 runs (one trial per call) on a grid no other test compiles; the CO runs meet
    # their goal at different trials, the BEA runs stop at max_iterations
    kw = dict(dt=0.0109, max_iterations=9, mu=np.array([0.005, 0.1, 0.005, 0.1, 0.005, 0.13]))

    def run(**extra):  # in lockstep: one program for the batch (a run queue compiles one per device)
        before = _iteration._cache_size()
        res = jilc.run_ilc(ROBOT, ESTIMATE, gains, ["bea", "co"] * 3, **kw, **extra, schedule="lockstep")
        return res, _iteration._cache_size() - before

    states = []
    recorded, programs = run(checkpoint=lambda s: states.append({k: np.copy(v) for k, v in s.items()}))
    assert programs == 1
    assert len(set(recorded.iterations.tolist())) > 1  # the runs end at different trials
    monkeypatch.setattr(memory, "RECORD_GRID_BYTES", 0)
    rerun, programs = run()
    assert programs == 2
    partly = next(s for s in states if 0 < s["active"].sum() < len(s["active"]))
    monkeypatch.undo()
    resumed, _ = run(resume_from=partly)
    for res in (rerun, resumed):
        for field in ("iterations", "converged", "stop_time", "max_abs_error", "u", "q"):
            np.testing.assert_array_equal(getattr(res, field), getattr(recorded, field), err_msg=field)


@pytest.mark.slow
def test_measuring_iteration_leaves_u_and_matches_the_learning_one():
    batch = prepare(ROBOT, ESTIMATE, SET1, ["bea", "co"], dt=DT)
    st, B = batch.st, 2
    u0 = np.random.default_rng(0).normal(size=(st.samples, B))
    args = lambda: tuple(jnp.asarray(u0 * (i + 1)) for i in range(3))
    active = jnp.ones(B, bool)
    u_learn, s_learn, _, q_learn = _iteration(st, batch.p, args(), active, False, record=True)
    u_meas, s_meas, _, q_meas = _iteration(st, batch.p, args(), active, False, record=True, learn=False)
    for i in range(3):
        np.testing.assert_array_equal(np.asarray(u_meas[i]), u0 * (i + 1))
        np.testing.assert_array_equal(np.asarray(q_meas[i]), np.asarray(q_learn[i]))
    assert not np.array_equal(np.asarray(u_learn[0]), u0)
    for a, b in zip(s_learn, s_meas):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# --- more than three joints ----------------------------------------------------------


@pytest.mark.slow
def test_four_joint_chain_learns_and_batch_equals_single_runs():
    """n > 3 takes the Cholesky path (its ties materialise A, then q''). A random
    4-joint chain with an exact model tracking its own reference: unconstrained ILC
    lowers the error in every iteration, and the batch equals its single runs."""
    robot = random_robot(2, 4)
    amp = jnp.array([0.3, 0.2, 0.1, 0.1])

    def reference(t):
        t = jnp.asarray(t)[..., None]
        return amp * jnp.sin(t), amp * jnp.cos(t), -amp * jnp.sin(t)

    gains = jilc.Gains(*[np.full(4, v) for v in (100.0, 40.0, 50.0, 10.0)])
    kw = dict(dt=DT, max_iterations=4, mu=1e-9, reference=reference,
              disturbance=lambda t: 0.1 * reference(t)[0])
    both = jilc.run_ilc(robot, robot, gains, ["ilc", "bea"], **kw)
    err = both.error_norm_max[0]
    assert np.all(np.diff(err) < 0) and err[-1] < 0.3 * err[0], err
    for b, algorithm in enumerate(["ilc", "bea"]):
        one = jilc.run_ilc(robot, robot, gains, algorithm, **kw)
        np.testing.assert_allclose(one.u[0], both.u[b], rtol=0, atol=1e-12 * np.abs(both.u[b]).max())
        np.testing.assert_array_equal(one.cut[0], both.cut[b])


# --- float32 ------------------------------------------------------------------------


def test_float32_program_has_no_float64():
    import re

    import jax.numpy as jnp

    batch = prepare(ROBOT, ESTIMATE, SET1, ["bea", "co"], dt=0.1, dtype="float32")
    u = tuple(jnp.zeros((batch.st.samples, 2), jnp.float32) for _ in range(3))
    text = _iteration.lower(batch.st, batch.p, u, jnp.ones(2, bool), False).as_text()
    assert "f32" in text and not re.search(r"\bf64\b|xf64|f64\[", text)


@pytest.mark.slow
def test_float32_run_tracks_float64_to_single_precision():
    kw = dict(max_iterations=4, mu=1e-12, eps=1.0)
    r64 = _single(["bea", "co", "ilc"], **kw)
    r32 = _single(["bea", "co", "ilc"], dtype="float32", **kw)
    assert r32.u.dtype == np.float64 and r32.max_abs_error.dtype == np.float64
    np.testing.assert_array_equal(r32.cut, r64.cut)
    np.testing.assert_allclose(r32.max_abs_error, r64.max_abs_error, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(r32.u, r64.u, rtol=0, atol=1e-4 * np.abs(r64.u).max())  # measured 1.8e-5
    assert not np.array_equal(r32.u, r64.u)  # it really ran in single precision


def test_bad_dtype_is_refused():
    with pytest.raises(ValueError, match=r"^dtype: .*'float16'"):
        _single("bea", dtype="float16")
