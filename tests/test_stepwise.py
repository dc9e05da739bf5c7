"""The step-wise API (jilc/stepwise): init / monitor / update / export against run_ilc.

jilc's own simulated arm runs in a separate process (a ``multiprocessing`` pipe, as a
robot's controller would) and is driven one trial at a time through the step-wise
API by a learner in another process, which also runs each configuration as a
single run of run_ilc. Both processes start with ``jilc.stepwise.simulator.
exact_flags`` (XLA without fused multiply-adds: the plant's program, the learner's
update and the engine's trial then round every operation alike), and the
iteration counts, cut trials, stop samples, the measured positions, the error
maxima and u are equal to run_ilc's to the last bit.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import warnings

import jax
import numpy as np
import pytest

import jilc
from jilc import stepwise as sw
from jilc.stepwise.simulator import SimulatedArm, exact_flags, serve

DT, MU, MAX_IT = 1e-2, 0.05, 40
SETS, ALGOS = ("set1", "set2", "set3"), ("bea", "co", "ilc")


def _config():
    robot, estimate, kw = jilc.calibrated_model()
    runs = [(a, s) for a in ALGOS for s in SETS]
    arm = dict(dt=DT, disturbance_placement=kw["disturbance_placement"], disturbance_scale=kw["disturbance_scale"])
    learner = dict(dt=DT, mu=MU, co_margin=kw["co_margin"])
    return robot, estimate, kw, runs, arm, learner


def _specs():
    robot, estimate, kw, runs, arm, learner = _config()
    return [(dict(robot=robot, estimate=estimate, gains=jilc.paper_gains(s), **arm),
             dict(estimate=estimate, gains=jilc.paper_gains(s), algorithm=a, **learner)) for a, s in runs]


def _lab(conn, plant):
    """The learner's process: every configuration as a single run of run_ilc and through
    the step-wise API against the plant process on ``plant``; sends back plain arrays."""
    robot, estimate, kw, runs, _, _ = _config()
    out = []
    for r, (_, learner_kw) in enumerate(_specs()):
        L = sw.init(**learner_kw)
        plant.send(("trial", r, L.u))  # the plant runs trial 0 while run_ilc runs
        res = jilc.run_ilc(robot, estimate, learner_kw["gains"], runs[r][0], dt=DT, mu=MU, max_iterations=MAX_IT,
                           save_trajectories=1, **kw)
        reports, measured, u_last = [], [], L.u
        for k in range(MAX_IT):
            if k:
                plant.send(("trial", r, L.u))
            trial = plant.recv()
            if not isinstance(trial, sw.Trial):
                conn.send(("error", trial))
                return
            u_last = L.u
            measured.append(trial.q)
            L = sw.update(L, trial)
            reports.append(L.last)
            if L.converged or L.diverged:
                break
        ref = {f: np.asarray(getattr(res, f))[0] for f in ("trials", "converged", "cut", "stop_joint", "stop_time",
                                                            "max_abs_error", "u", "traj")}
        out.append(dict(ref=ref, k=L.k, converged=L.converged, reports=reports, measured=measured,
                        u=L.u if (L.converged or L.diverged) else u_last, dt=res.dt, N=L.N))
    conn.send(out)


@pytest.fixture(scope="module")
def exact():
    """The lab and the plant processes, both started without fused multiply-adds."""
    ctx = mp.get_context("spawn")
    lab_end, lab_child = ctx.Pipe()
    plant_end, plant_child = ctx.Pipe()
    old = os.environ.get("XLA_FLAGS")
    os.environ["XLA_FLAGS"] = exact_flags(old or "")
    try:
        procs = [ctx.Process(target=serve, args=(plant_child, _specs()), daemon=True),
                 ctx.Process(target=_lab, args=(lab_child, plant_end), daemon=True)]
        for proc in procs:
            proc.start()
    finally:
        if old is None:
            os.environ.pop("XLA_FLAGS")
        else:
            os.environ["XLA_FLAGS"] = old
    try:
        if not lab_end.poll(600):
            raise TimeoutError("the lab process sent nothing in 600 s")
        out = lab_end.recv()
    finally:
        plant_end.send(("close",))
        for proc in procs:
            proc.join(30)
    assert not (isinstance(out, tuple) and out[0] == "error"), out
    return out


@pytest.fixture(scope="module")
def first():
    """BEA on gain set 1: the learner at u_0 = 0 and its trial on jilc's arm (in this process)."""
    spec = _specs()[0]
    L = sw.init(**spec[1])
    return L, SimulatedArm(**spec[0]).run(L.u, sw.monitor_function(L))


def test_a_trial_on_the_reference_meets_the_goal_and_keeps_u(first):
    L = first[0]
    with jax.enable_x64(True):
        ref = [np.asarray(x, dtype=np.float64) for x in jilc.desired(L.t)]
    nxt = sw.update(L, sw.Trial(t=L.t, q=ref[0], qd=ref[1], qdd=ref[2]))
    assert nxt.converged and not nxt.diverged and nxt.k == 1
    assert not nxt.last.cut and nxt.last.j_star == L.N + 1 and nxt.last.stop_joint == -1
    assert np.max(nxt.last.max_abs_error) <= 1e-12  # the learner's reference is jilc.desired
    np.testing.assert_array_equal(nxt.u, L.u)


def test_equal_to_run_ilc(exact):
    assert all(o["ref"]["converged"] for o in exact)  # the comparison covers converged runs of every rule and set
    assert sum(o["ref"]["cut"].sum() for o in exact[:6]) > 0  # and cut trials
    for o in exact:
        ref, reports, K = o["ref"], o["reports"], int(o["ref"]["trials"])
        for k, q in enumerate(o["measured"]):  # the plant process's trials are the engine's
            np.testing.assert_array_equal(q, ref["traj"][k, :len(q)])
        assert o["k"] == K and o["converged"]
        assert [r.cut for r in reports] == ref["cut"][:K].tolist()
        assert [r.stop_joint for r in reports] == ref["stop_joint"][:K].tolist()
        j_star = np.array([min(r.j_star, o["N"]) for r in reports])  # the monitor's stop is the engine's cut
        np.testing.assert_array_equal(j_star * o["dt"], ref["stop_time"][:K])
        np.testing.assert_array_equal(np.array([r.max_abs_error for r in reports]), ref["max_abs_error"][:K])
        np.testing.assert_array_equal(o["u"], ref["u"])


def test_exact_flags_cap_the_isa_once():
    assert exact_flags("") == "--xla_cpu_max_isa=AVX"
    assert exact_flags("--a=1 --xla_cpu_max_isa=AVX2 --b") == "--a=1 --b --xla_cpu_max_isa=AVX"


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
