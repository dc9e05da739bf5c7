"""The step-wise API (jilc/stepwise): init / monitor / update / export against run_ilc.

jilc's own simulated arm runs in a separate process (a ``multiprocessing`` pipe, as a
robot's controller would) and is driven one trial at a time through the step-wise
API; its iteration counts, cut trials and stop samples equal run_ilc's exactly, and
its u, error maxima and the measured positions to within 1e-12. Not to the last bit:
the plant process compiles the closed loop as a program of its own and the
step-wise update reads y'' as an input, and XLA fuses (and contracts products into
FMAs) differently there than in the engine's trial, so already the positions a
trial measures can differ in their last bits from run_ilc's recorded ones.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import warnings

import jax
import numpy as np
import pytest

import jilc
from jilc import stepwise as sw
from jilc.stepwise.simulator import serve

DT, MU, MAX_IT = 1e-2, 0.05, 40
SETS, ALGOS = ("set1", "set2", "set3"), ("bea", "co", "ilc")
TOL = 1e-12  # u, error maxima, positions: the engine's fusion vs the plant's and the update's


def _config():
    robot, estimate, kw = jilc.calibrated_model()
    runs = [(a, s) for a in ALGOS for s in SETS]
    arm = dict(dt=DT, disturbance_placement=kw["disturbance_placement"], disturbance_scale=kw["disturbance_scale"])
    learner = dict(dt=DT, mu=MU, co_margin=kw["co_margin"])
    return robot, estimate, kw, runs, arm, learner


@pytest.fixture(scope="module")
def both():
    robot, estimate, kw, runs, arm, learner = _config()
    gains = [jilc.paper_gains(s) for _, s in runs]
    specs = [(dict(robot=robot, estimate=estimate, gains=g, **arm),
              dict(estimate=estimate, gains=g, algorithm=a, **learner)) for (a, _), g in zip(runs, gains)]
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=serve, args=(child, specs), daemon=True)
    proc.start()
    out = []
    try:
        L = sw.init(**specs[0][1])
        parent.send(("trial", 0, L.u))  # the plant process starts (imports, compiles) while run_ilc runs
        res = jilc.run_ilc(robot, estimate, jilc.stack_gains(gains), [a for a, _ in runs], dt=DT, mu=MU,
                           max_iterations=MAX_IT, save_trajectories=1, **kw)
        with jax.enable_x64(True):
            ref = [np.asarray(x, dtype=np.float64) for x in jilc.desired(L.t)]
        perfect = (L, sw.update(L, sw.Trial(t=L.t, q=ref[0], qd=ref[1], qdd=ref[2])))  # while the plant starts
        for r, spec in enumerate(specs):
            L = L if r == 0 else sw.init(**spec[1])
            reports, u_last, measured = [], L.u, []
            for k in range(MAX_IT):
                if r or k:
                    parent.send(("trial", r, L.u))
                trial = parent.recv()
                assert isinstance(trial, sw.Trial), trial
                u_last = L.u
                measured.append(trial.q)
                L = sw.update(L, trial)
                reports.append(L.last)
                if L.converged or L.diverged:
                    break
                if r == 0 and k == 0:
                    first = (sw.init(**spec[1]), trial)  # BEA, set1: u_0 = 0 and its trial
            out.append((L, reports, L.u if (L.converged or L.diverged) else u_last, measured))
    finally:
        parent.send(("close",))
        proc.join(30)
    return res, out, first, perfect


@pytest.fixture(scope="module")
def first(both):
    return both[2]


def test_a_trial_on_the_reference_meets_the_goal_and_keeps_u(both):
    L, nxt = both[3]
    assert nxt.converged and not nxt.diverged and nxt.k == 1
    assert not nxt.last.cut and nxt.last.j_star == L.N + 1 and nxt.last.stop_joint == -1
    assert np.max(nxt.last.max_abs_error) <= 1e-12  # the learner's reference is jilc.desired
    np.testing.assert_array_equal(nxt.u, L.u)


def test_equal_to_run_ilc(both):
    res, out = both[:2]
    assert res.converged.all()  # the comparison covers converged runs of every rule and gain set
    assert res.cut_trials[:6].sum() > 0  # and cut trials
    traj = np.asarray(res.traj)  # (B, trials, N + 1, n) every trial's positions
    for b, (L, reports, u, measured) in enumerate(out):
        K = res.trials[b]
        for k, q in enumerate(measured):  # the plant process's trials are the engine's
            assert np.max(np.abs(q - traj[b, k, :len(q)])) <= TOL
        assert L.k == K and L.converged
        assert [r.cut for r in reports] == res.cut[b, :K].tolist()
        assert [r.stop_joint for r in reports] == res.stop_joint[b, :K].tolist()
        j_star = np.array([min(r.j_star, L.N) for r in reports])
        np.testing.assert_array_equal(j_star * res.dt, res.stop_time[b, :K])
        err = np.array([r.max_abs_error for r in reports])
        assert np.max(np.abs(err - res.max_abs_error[b, :K])) <= TOL
        assert np.max(np.abs(u - res.u[b])) <= TOL


def test_monitor_per_sample_is_the_simulators_stop(first):
    L, trial = first
    assert trial.stop is not None  # u_0 = 0: BEA cuts the first trial
    flags = [sw.monitor(L, j, trial.q[j]) for j in range(trial.stop + 1)]
    assert flags == [False] * trial.stop + [True]


@pytest.mark.parametrize("field,value,message", [
    ("q", "nan", "trial.q: non-finite"),
    ("q", "short", "trial.t: "),
    ("t", "reversed", "trial.t: not strictly increasing"),
    ("stop", 10 ** 6, "trial.stop: must be None or an integer"),
    ("t", "off", "trial.t: sample"),
])
def test_bad_trial_one_line_error_state_unchanged(first, field, value, message):
    L, trial = first
    t, q = trial.t.copy(), trial.q.copy()
    if value == "nan":
        q[3, 1] = np.nan
        trial = trial._replace(q=q)
    elif value == "short":
        trial = trial._replace(t=t[:-1], q=q[:-1], qd=trial.qd[:-1], qdd=trial.qdd[:-1])
    elif value == "reversed":
        t[4] = t[3]
        trial = trial._replace(t=t)
    elif value == "off":
        t[2] += 0.6 * L.dt
        trial = trial._replace(t=t)
    else:
        trial = trial._replace(**{field: value})
    u0 = L.u.copy()
    with pytest.raises(ValueError, match=message) as info:
        sw.update(L, trial)
    assert "\n" not in str(info.value)
    assert L.k == 0 and np.array_equal(L.u, u0) and L.last is None


def test_update_learns_before_the_stop_and_reports_limits(first):
    L, trial = first
    L_lim = sw.init(jilc.calibrated_model()[1], jilc.paper_gains("set1"),
                    "bea", dt=DT, mu=MU, co_margin=jilc.calibrated_model()[2]["co_margin"], u_max=[1e-3] * 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        nxt = sw.update(L_lim, trial)
    assert any("u_max: u_1 exceeds" in str(w.message) for w in caught)
    assert nxt.last.u_excess.max() > 0 and nxt.k == 1
    s = trial.stop
    assert np.all(nxt.u[s:] == 0.0) and np.any(nxt.u[:s] != 0.0)  # u_1 = u_0 from j* on
    # without rates the learner's estimator gives them (here one that knows the exact ones)
    exact = dataclasses.replace(L, derivatives=lambda t, y: (trial.qd[:len(t)], trial.qdd[:len(t)]))
    np.testing.assert_array_equal(sw.update(exact, trial._replace(qd=None, qdd=None)).u, sw.update(L, trial).u)
    bad = dataclasses.replace(L, derivatives=lambda t, y: (np.full_like(y, np.nan), y))
    with pytest.raises(ValueError, match=r"^derivatives: the estimated qd must be finite"):
        sw.update(bad, trial._replace(qd=None, qdd=None))
    est = sw.update(L, trial._replace(qd=None, qdd=None))  # central differences: same stop, another u
    assert est.last.j_star == nxt.last.j_star and not np.array_equal(est.u, nxt.u)


def test_central_differences_exact_on_quadratics():
    t = np.cumsum(np.r_[0.0, np.full(9, 0.1) + 0.01 * np.arange(9)])
    y = np.stack([3 * t ** 2 - t + 1, -t ** 2], axis=1)
    yd, ydd = sw.central_differences(t, y)
    np.testing.assert_allclose(yd, np.stack([6 * t - 1, -2 * t], 1), atol=1e-12)
    np.testing.assert_allclose(ydd, np.stack([6 + 0 * t, -2 + 0 * t], 1), atol=1e-9)


def test_export_zero_order_hold(first, tmp_path):
    L, _ = first
    u = np.arange(L.N + 1)[:, None] * np.array([1.0, 2.0, 3.0])
    L = sw.init(jilc.calibrated_model()[1], jilc.paper_gains("set1"), "bea", dt=DT, u0=u)
    t, v = sw.export(L, 1000.0, tmp_path / "u.csv")
    j = np.minimum(np.floor(t / L.dt + 1e-9).astype(int), L.N)
    np.testing.assert_array_equal(v, u[j])
    assert t[0] == 0 and abs(t[-1] - L.N * L.dt) < 1e-3
    back = np.loadtxt(tmp_path / "u.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 1:], v)
    with pytest.raises(ValueError, match="rate: must be"):
        sw.export(L, 0.0)
