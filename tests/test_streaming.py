"""The streamed queue (jilc.engine.executors.streaming) gives lockstep's results bit for
bit on a mixed batch whose runs stop at trials 4 to 8 (tests/test_executors.py's),
through a bounded number of compiled programs; its lane usage is counted by hand; it
resumes from its own checkpoint taken mid-queue and from a lockstep one."""

from __future__ import annotations

import time

import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine.executors import Context, Lockstep, Streaming
from jilc.engine.iteration import batched_iteration
from jilc.engine.options import RunOptions
from jilc.engine.state import LoopState, final_result
from tests.distributed_worker import arrays

from tests.test_executors import ALGOS, ESTIMATE, GAINS, KW, ROBOT, SETS  # the mixed batch of the executors' tests


def _prepared():
    options = RunOptions(**KW)
    batch = prepare(ROBOT, ESTIMATE, GAINS, ALGOS, **options.batch_args())
    return batch, options


def _run(executor, state=None, **ctx_extra):
    """(IlcResult, Outcome) of the batch run by ``executor`` from ``state`` (u_0 = 0)."""
    batch, options = _prepared()
    ctx = Context.of(batch, options, time.perf_counter())._replace(**ctx_extra)
    st = batch.st
    shape = (len(ALGOS), st.N, st.n, ctx.K)
    state = LoopState.initial(*shape) if state is None else LoopState.from_dict(state, *shape)
    out = executor.run(batch, state, ctx)
    return final_result(batch, out.state, out.u, out.q, ctx.traj_idx, ctx.start), out


def _equal(reference, res):
    A, B = arrays(reference), arrays(res)
    assert sorted(A) == sorted(B)
    for key in A:
        np.testing.assert_array_equal(B[key], A[key], err_msg=key)


@pytest.fixture(scope="module")
def lockstep():
    return _run(Lockstep(1, record=True))[0]


@pytest.fixture(scope="module")
def streamed():
    """Four lanes, then two: the six runs pass through in turn; the compiles it made.
    (A width of one lane per device is left out: XLA compiles a batch of one run
    apart, to rounding; tests/test_runqueue.py.)"""
    before = batched_iteration._cache_size()
    res, out = _run(Streaming((4, 2)))
    return res, out, batched_iteration._cache_size() - before


def test_the_batch_is_mixed(lockstep):
    assert lockstep.iterations.tolist() == [5, 6, 8, 8, 4, 8]
    assert lockstep.cut_trials.tolist() == [0, 0, 9, 9, 2, 8]


def test_a_streamed_queue_has_lockstep_results_bit_for_bit(lockstep, streamed):
    _equal(lockstep, streamed[0])


def test_the_stream_compiles_one_program_per_width(streamed):
    assert 1 <= streamed[2] <= 2  # widths (4, 2): one program each (fewer if compiled already)
    before = batched_iteration._cache_size()
    _run(Streaming((4, 2)))
    assert batched_iteration._cache_size() == before  # a second run compiles nothing


def test_the_lane_usage_by_hand(lockstep, streamed):
    """Runs of 6, 7, 9, 9, 5, 9 trials (45) through 4 lanes: runs 0-3 start at call 0;
    run 4 takes run 0's lane at call 6 (ends after call 10), run 5 run 1's at call 7
    (ends after call 15); runs 2 and 3 end after call 8, leaving 2 runs and no pending
    one: compacted to 2 lanes. 9 calls x 4 lanes + 7 calls x 2 lanes = 50."""
    usage = streamed[1].usage
    assert usage.run_trials == int(lockstep.trials.sum()) == 45
    assert usage.compactions == 1 and usage.lane_trials == 50
    assert usage.utilisation == pytest.approx(45 / 50)
    assert 0 < usage.cut_samples < usage.run_samples  # the BEA runs are cut in every trial


def test_the_cut_share_from_the_recorded_trials_is_the_executors(streamed):
    """jilc.bench.user.cut_from_trials (the bench's grid row) recomputes the stream's
    cut samples from the runs' recorded T_k alone; the rounding to the trial's own
    chunk is at most chunk - 1 samples per cut trial."""
    from jilc.bench.user import cut_from_trials

    res, out, _ = streamed
    st = _prepared()[0].st
    usage = out.usage
    trials = cut_from_trials(res.stop_time, res.cut, float(res.t[-1]), len(res.t) - 1, usage.run_samples, st.chunk)
    assert trials["cut_samples"] == usage.cut_samples > 0
    assert trials["cut_share"] == pytest.approx(usage.cut_share)
    assert 0 < trials["rounding_samples"] <= (st.chunk - 1) * int(res.cut.sum())
    assert trials["rounding_share"] + trials["waiting_share"] == pytest.approx(usage.cut_share)


def test_the_streams_calls_counted_on_the_host():
    """jilc.bench.user.stream_calls replays the refill from the runs' trial counts. By
    hand, runs of 6, 7, 9, 9, 5, 9 trials through one width of 4 lanes: runs 0-3 start
    in call 1, run 4 enters in call 7 (to call 11), run 5 in call 8 (to call 16): 16
    calls, 45 of 64 lane-trials busy. Longest first (9, 9, 9, 7, 6, 5): the 6 enters in
    call 8 (to 13), the 5 in call 10 (to 14): 14 calls. No schedule of 4 lanes takes
    fewer than ceil(45 / 4) = 12."""
    from jilc.bench.user import lane_bounds, stream_calls

    res, out = _run(Streaming((4,)))
    assert res.trials.tolist() == [6, 7, 9, 9, 5, 9]
    assert out.usage.width == 4 and out.usage.lane_trials == 4 * stream_calls(res.trials, 4) == 4 * 16
    samples = _prepared()[0].st.samples  # the empty lanes of a call run as long as its runs
    assert out.usage.run_samples < out.usage.lane_samples <= out.usage.lane_trials * samples
    assert out.usage.first_call_s > 0 and out.usage.calls_s > 0
    b = lane_bounds(res.trials, 4)
    assert b["queue_order"] == out.usage.utilisation == 45 / 64
    assert (b["longest_first"], b["ceiling"]) == (45 / 56, 45 / 48)


def test_lockstep_usage_is_what_it_wastes(lockstep):
    """Lockstep runs 6 lanes for 9 calls: 45 of 54 lane-trials are trials of a run."""
    assert lockstep.trials.sum() / (6 * lockstep.trials.max()) == pytest.approx(45 / 54)


def test_sharded_lanes_have_lockstep_results_bit_for_bit(lockstep):
    _equal(lockstep, _run(Streaming((4,), shards=2))[0])


def test_the_planner_streams_big_batches_through_one_width():
    from jilc.engine import planner
    from jilc.engine.thresholds import RECORD_GRID_BYTES, STREAM_BATCH, STREAM_LANES

    assert (STREAM_BATCH, STREAM_LANES) == (64, 512)
    st = _prepared()[0].st
    cpu2 = planner.Machine(devices=2, processes=1, cpu=True, memory=planner.Available(shared=2 ** 40))
    gains = jilc.stack_gains([SETS[b % 3] for b in range(STREAM_BATCH)])
    big = prepare(ROBOT, ESTIMATE, gains, ["bea"] * STREAM_BATCH, dt=1e-2)
    assert planner.plan(big, RunOptions(dt=1e-2), cpu2) == Streaming((64,), 2)
    assert planner.plan(big, RunOptions(dt=1e-2, schedule="lockstep"), cpu2) == Lockstep(2, record=True)
    assert planner.plan(big, RunOptions(dt=1e-2, save_trajectories=10), cpu2) == Lockstep(2, record=True)
    assert planner.stream_lanes(2048, st, 2) == STREAM_LANES and planner.stream_lanes(7, st, 2) == 8
    assert RECORD_GRID_BYTES // (st.samples * st.n * 8) > STREAM_LANES  # dt = 1e-2: the grid bound does not bind
    with pytest.raises(ValueError, match="schedule: a streamed checkpoint"):
        planner.plan(big, RunOptions(dt=1e-2, schedule="lockstep", resume_from={"streamed": 1, "next_k": 0}), cpu2)
    with pytest.raises(ValueError, match=r"schedule: 'stream' saves no trajectories"):
        planner.plan(big, RunOptions(dt=1e-2, schedule="stream", save_trajectories=10), cpu2)


def test_a_stream_resumes_from_its_checkpoint_mid_queue(lockstep):
    """Killed after its 7th call (runs finished, in lanes, pending): resumed, the
    results equal the uninterrupted run's."""
    saved = []

    def checkpoint(state):
        saved.append({k: np.copy(v) for k, v in state.items()})
        if len(saved) == 7:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        _run(Streaming((4, 2)), checkpoint=checkpoint)
    mid = saved[-1]
    assert int(mid["streamed"]) == 1
    assert (~mid["active"]).any() and (mid["iterations"] < 0).any()  # finished and pending runs
    _equal(lockstep, _run(Streaming((4, 2)), state=mid)[0])


def test_a_stream_resumes_from_a_lockstep_checkpoint(lockstep):
    saved = []
    _run(Lockstep(1, record=True), checkpoint=lambda s: saved.append({k: np.copy(v) for k, v in s.items()}))
    mid = saved[5]  # after trial 5: runs 0 and 4 have met their goal
    assert not mid["active"][0] and mid["active"][2]
    _equal(lockstep, _run(Streaming((4, 2)), state=mid)[0])
