"""A small batch on several devices as a run queue (jilc.engine.executors.runqueue): each run its
own ILC loop on one of the devices, with the results of the batch in lockstep and of a
plain loop of single runs, one progress sequence, errors raised in the caller, and the
choice of schedule by hand-checkable cases."""

from __future__ import annotations

import threading

import jax
import numpy as np
import pytest

import jilc
from jilc.engine.executors import Lockstep
from jilc.engine.planner import schedule as choose_schedule
from jilc.engine.thresholds import QUEUE_RUNS
from tests.distributed_worker import arrays

ROBOT, ESTIMATE = jilc.paper_robot(), jilc.paper_estimate()
SETS = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
KW = dict(dt=0.0131, max_iterations=6)  # a grid no other test compiles
ROUNDING = 1e-12  # a run alone and in a batch of several per device are compiled apart


def _batch(B: int):
    algos = ["bea", "co", "ilc"] * B
    return jilc.stack_gains([SETS[b % 3] for b in range(B)]), algos[:B]


def _same(a, b, rtol=ROUNDING):
    A, B = arrays(a), arrays(b)
    assert sorted(A) == sorted(B)
    for key in A:
        if np.asarray(A[key]).dtype.kind == "f":
            np.testing.assert_allclose(B[key], A[key], rtol=rtol, atol=1e-12, err_msg=key)
        else:
            np.testing.assert_array_equal(B[key], A[key], err_msg=key)


@pytest.fixture
def placed(monkeypatch):
    """The (runs, device, thread) of every loop run_ilc runs (each a Lockstep executor's)."""
    seen, real = [], Lockstep.run

    def spy(self, batch, s, ctx):
        seen.append((tuple(batch.algorithms), self.device, threading.get_ident()))
        return real(self, batch, s, ctx)

    monkeypatch.setattr(Lockstep, "run", spy)
    return seen


def test_the_schedule_by_hand_checkable_cases():
    auto = dict(multiprocess=False, checkpoint=False, resumed=False, pipeline=None)
    assert QUEUE_RUNS == 4
    # the queue for 2 .. 4 runs per device on several devices
    assert [choose_schedule(None, B, 2, **auto) for B in (1, 2, 6, 8, 9, 1024)] == (
        ["lockstep"] + ["queue"] * 3 + ["lockstep"] * 2)
    assert choose_schedule(None, 12, 3, **auto) == "queue" and choose_schedule(None, 13, 3, **auto) == "lockstep"
    assert choose_schedule(None, 6, 1, **auto) == "lockstep"  # one device
    assert choose_schedule(None, 6, 2, **auto, cpu=False) == "lockstep"  # an accelerator
    for other in (dict(multiprocess=True), dict(checkpoint=True), dict(resumed=True), dict(pipeline=4)):
        assert choose_schedule(None, 6, 2, **{**auto, **other}) == "lockstep", other
    assert choose_schedule(None, 6, 2, **{**auto, "pipeline": 1}) == "queue"  # one trial per call either way
    assert choose_schedule("lockstep", 6, 2, **auto) == "lockstep"
    assert choose_schedule("queue", 1024, 2, **auto) == "queue"  # asked for: any size
    for bad, match in ((dict(schedule="async"), "schedule: must be one of .* got 'async'"),
                       (dict(schedule="queue", checkpoint=True), "schedule: 'queue' takes no checkpoint"),
                       (dict(schedule="queue", resumed=True), "schedule: 'queue' takes no checkpoint"),
                       (dict(schedule="queue", pipeline=4), "schedule: 'queue' runs one trial per call, got pipeline=4"),
                       (dict(schedule="queue", multiprocess=True), "schedule: 'queue' runs in one process")):
        with pytest.raises(ValueError, match=match):
            choose_schedule(bad.pop("schedule"), 6, 2, **{**auto, **bad})


@pytest.mark.slow
def test_a_run_queue_has_the_results_of_lockstep_and_of_single_runs(placed):
    """5 runs of the three algorithms, trajectories saved: the default schedule runs each
    run alone, two worker threads (one per device) calling one program on the first
    device; the results are those of the batch in lockstep and of each run alone, to
    rounding."""
    assert len(jax.devices()) >= 2, "conftest should have split the host CPU into devices"
    gains, algos = _batch(5)
    kw = dict(KW, save_trajectories=50)
    queued = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, **kw)
    runs = [(a, d) for a, d, _ in placed]
    assert sorted(a for a, _ in runs) == sorted((a,) for a in algos)  # each run once, alone
    assert {d for _, d in runs} == {jax.devices()[0]}  # one program
    assert len({t for *_, t in placed}) == 2  # by two worker threads
    placed.clear()
    lockstep = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, schedule="lockstep", **kw)
    assert [(a, d) for a, d, _ in placed] == [(tuple(algos), None)]
    _same(lockstep, queued)
    np.testing.assert_allclose(queued.traj, lockstep.traj, rtol=ROUNDING, atol=1e-12)
    assert queued.algorithm == tuple(algos) and queued.iterations.tolist() == lockstep.iterations.tolist()
    for b in range(5):  # a plain loop of single runs (one device, pipelined)
        alone = jilc.run_ilc(ROBOT, ESTIMATE, gains.__class__(*[np.asarray(g)[b] for g in gains]), algos[b], **kw)
        for key, value in arrays(alone).items():
            if key in ("t",):
                continue
            np.testing.assert_allclose(arrays(queued)[key][b], value[0], rtol=1e-11, atol=1e-12, err_msg=key)


@pytest.mark.slow
def test_a_run_queue_reports_one_progress_sequence():
    gains, algos = _batch(4)
    seen = []
    res = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, progress=lambda k, info: seen.append((k, info)), **KW)
    assert len(seen) == int(res.trials.sum())  # one call per trial of every run
    ks, infos = [k for k, _ in seen], [i for _, i in seen]
    assert ks == sorted(ks) and ks[-1] == res.iterations.max()  # the furthest iteration any run reached
    assert {i["total"] for i in infos} == {4}
    assert [i["finished"] for i in infos] == sorted(i["finished"] for i in infos)
    assert all(np.isfinite(i["worst_error"]) for i in infos)
    last = []  # the batch in lockstep ends with the same count of finished runs
    jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, progress=lambda k, info: last.append(info), schedule="lockstep",
                 **KW)
    assert infos[-1]["finished"] == last[-1]["finished"] and infos[-1]["total"] == last[-1]["total"]


def test_an_error_in_one_run_of_the_queue_is_raised_in_the_caller(monkeypatch):
    real = Lockstep.run

    def failing(self, batch, s, ctx):
        if batch.algorithms == ("co",):
            raise RuntimeError("the CO run failed")
        return real(self, batch, s, ctx)

    monkeypatch.setattr(Lockstep, "run", failing)
    gains, algos = _batch(3)
    with pytest.raises(RuntimeError, match="the CO run failed"):
        jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, **KW)


@pytest.mark.slow
def test_a_checkpointed_batch_runs_in_lockstep_and_a_queue_refuses_one(placed):
    gains, algos = _batch(4)
    jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, checkpoint=lambda s: None, **KW)
    assert [(a, d) for a, d, _ in placed] == [(tuple(algos), None)]
    with pytest.raises(ValueError, match="schedule: 'queue' takes no checkpoint"):
        jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, checkpoint=lambda s: None, schedule="queue", **KW)


def test_the_queue_computes_in_float64_where_the_process_does_not():
    """run_ilc switches 64-bit mode on for its call; the queue's worker threads too (JAX's
    setting is per thread)."""
    gains, algos = _batch(2)
    lockstep = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, schedule="lockstep", devices=2, **KW)
    jax.config.update("jax_enable_x64", False)
    try:
        queued = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, **KW)
    finally:
        jax.config.update("jax_enable_x64", True)
    _same(lockstep, queued)


def test_an_error_stops_the_other_workers_after_their_current_trial():
    """The progress callback fails at the third trial reported; the other worker reports
    at most one more trial (the one it was computing), then its run ends."""
    gains, algos = _batch(6)
    calls = []

    def progress(k, info):
        calls.append(threading.get_ident())
        if len(calls) == 3:
            raise RuntimeError("progress failed")

    with pytest.raises(RuntimeError, match="progress failed"):
        jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, progress=progress, **dict(KW, max_iterations=50))
    assert len(calls) <= 4
