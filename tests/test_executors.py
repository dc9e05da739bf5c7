"""Every executor (jilc.engine.executors) gives the results of lockstep on one device:
a mixed batch (unconstrained, BEA and CO runs that stop at different trials, some
cut in every trial, some in none) run by each executor directly, and by wrappers
around other inner executors than the planner's."""

from __future__ import annotations

import time

import jax
import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine.executors import Context, Lockstep, Pipelined, RunQueue, SubBatches
from jilc.engine.options import RunOptions
from jilc.engine.state import LoopState, final_result
from tests.distributed_worker import arrays

ROBOT, ESTIMATE = jilc.paper_robot(), jilc.paper_estimate()
SETS = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
GAINS = jilc.stack_gains([SETS[b % 3] for b in range(6)])
ALGOS = ["ilc", "ilc", "bea", "bea", "co", "co"]
# the runs meet their goal at trials 5, 6 and 4, or run to max_iterations; the BEA
# runs are cut in every trial, one CO run in 2, the other in all (checked below)
KW = dict(dt=1e-2, max_iterations=9, mu=np.array([0.05, 0.1, 0.2, 0.1, 0.2, 0.3]),
          eps=np.array([0.3, 0.3, 0.3, 0.12, 0.3, 0.12]))
# the loosest of the suite's tolerances between programs compiled apart (tests/test_pipeline.py)
ROUNDING = 1e-11


def _run(executor, **extra):
    """The IlcResult of the batch run by ``executor`` (run_ilc's steps, with the executor given)."""
    options = RunOptions(**{**KW, **extra})
    batch = prepare(ROBOT, ESTIMATE, GAINS, ALGOS, **options.batch_args())
    ctx = Context.of(batch, options, time.perf_counter())
    st = batch.st
    state = LoopState.initial(len(ALGOS), st.N, st.n, ctx.K, 0 if ctx.traj_idx is None else len(ctx.traj_idx))
    out = executor.run(batch, state, ctx)
    return final_result(batch, out.state, out.u, out.q, ctx.traj_idx, ctx.start)


def _same(reference, res):
    A, B = arrays(reference), arrays(res)
    assert sorted(A) == sorted(B)
    for key in A:
        if A[key].dtype.kind == "f":
            np.testing.assert_allclose(B[key], A[key], rtol=ROUNDING, atol=1e-12, err_msg=key)
        else:  # counts, flags, stop joints: equal
            np.testing.assert_array_equal(B[key], A[key], err_msg=key)


@pytest.fixture(scope="module")
def lockstep():
    return _run(Lockstep(1, record=True))


def test_the_batch_is_mixed(lockstep):
    assert lockstep.iterations.tolist() == [5, 6, 8, 8, 4, 8]
    assert lockstep.converged.tolist() == [True, True, False, False, True, False]
    assert lockstep.cut_trials.tolist() == [0, 0, 9, 9, 2, 8]


@pytest.mark.parametrize("executor", [
    Lockstep(1, record=False),  # the last trials' positions by a measuring rerun
    Lockstep(2, record=True),  # sharded over 2 devices
    Pipelined(4),
    RunQueue(2, Lockstep(1, record=True, device=jax.devices()[0])),
    SubBatches(2, 3, Lockstep(1, record=True)),
    SubBatches(4, 2, Lockstep(2, record=True)),  # the last sub-batch padded
    SubBatches(2, 3, Pipelined(8)),  # wrappers take any inner executor
    RunQueue(2, Pipelined(8)),
], ids=repr)
def test_every_executor_gives_the_results_of_lockstep(lockstep, executor):
    _same(lockstep, _run(executor))


@pytest.mark.parametrize("executor", [
    Lockstep(2, record=True),
    RunQueue(2, Lockstep(1, record=True, device=jax.devices()[0])),
    SubBatches(2, 3, Lockstep(1, record=True)),
], ids=repr)
def test_saved_trajectories_are_those_of_lockstep(executor):
    one = _run(Lockstep(1, record=True), save_trajectories=50)
    res = _run(executor, save_trajectories=50)
    _same(one, res)
    assert res.traj.shape == (6, 9, len(range(0, one.t.size, 50)), 3)
    np.testing.assert_allclose(res.traj, one.traj, rtol=ROUNDING, atol=1e-12)
    np.testing.assert_array_equal(res.traj_t, one.traj_t)


def test_run_ilc_runs_the_planners_executor(lockstep):
    """run_ilc's default for 6 runs on 2 CPU devices is a run queue (the planner's
    choice, tests/test_planner.py); its result is lockstep's."""
    _same(lockstep, jilc.run_ilc(ROBOT, ESTIMATE, GAINS, ALGOS, **KW))
