"""Pipelined iterations (engine/pipeline.py): P trials per compiled call, each one
sample behind the previous, give the results of one trial per call.

The reference is the ordinary loop (``pipeline=1``), run in the same process. Every
trial computes the same operations on the same values, but the two are compiled
differently: with one trial per call a batch of up to 8 runs is one kernel
(engine/runtime.py), a pipelined call of more than 8 trial-runs is not, and a batch
of one run is scalar code without the pipeline and vector code with it. Those round
differently (up to 2e-12 relative, measured), so the floats are compared to a
tolerance and the counts, flags and stop joints must be equal.
"""

import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine.iteration import compile_count
from jilc.engine.planner import pipeline_width, row_bytes

DT = 1e-2
ROBOT, ESTIMATE = jilc.paper_robot(), jilc.paper_estimate()
SETS = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
FIELDS = ("iterations", "trials", "converged", "diverged", "stop_time", "cut", "stop_joint",
          "max_abs_error", "error_norm_max", "u", "q")


def _run(gains, algos, **kw):
    kw.setdefault("dt", DT)
    return jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, **kw)


ROUNDING = 1e-11  # measured up to 1.8e-12 in u next to a cut that the later trials learn from


def _assert_same(a, b, rtol=ROUNDING):
    for f in FIELDS:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.shape == y.shape, f
        if rtol and x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-12, err_msg=f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)
    for k in a.excursion:
        if rtol and a.excursion[k].dtype.kind == "f":
            np.testing.assert_allclose(a.excursion[k], b.excursion[k], rtol=rtol, atol=1e-12, err_msg=k)
        else:
            np.testing.assert_array_equal(a.excursion[k], b.excursion[k], err_msg=k)


# Runs that stop at different trials inside one pipelined call: a loose goal that
# the unconstrained and the BEA run meet early, a CO run cut in most trials.
CASE = dict(mu=0.03, eps=np.array([0.3, 0.3, 0.12]), max_iterations=11)


@pytest.mark.slow
def test_pipelined_batch_equals_one_trial_per_call():
    gains, algos = jilc.stack_gains(SETS), ["ilc", "bea", "co"]
    one = _run(gains, algos, pipeline=1, **CASE)
    assert len(set(one.iterations.tolist())) > 1  # the runs stop at different trials
    assert one.cut.any()
    for P in (3, 8):  # blocks that end before and after the runs' last trials
        _assert_same(_run(gains, algos, pipeline=P, **CASE), one)


@pytest.mark.slow
def test_a_trial_shorter_than_the_pipeline_is_run_to_its_end():
    """11 samples (N + 1 not a whole number of the pipeline's chunks) and 8 trials per
    call: the last trial needs 18 steps, more than the samples' own chunks hold."""
    gains, kw = jilc.stack_gains(SETS[:2]), dict(dt=0.01, T=0.1, max_iterations=10, mu=1e-9)
    one = _run(gains, ["ilc", "ilc"], pipeline=1, **kw)
    _assert_same(_run(gains, ["ilc", "ilc"], pipeline=8, **kw), one)


def test_pipelined_single_run_equals_the_loop_to_rounding():
    for algo, g in (("ilc", SETS[2]), ("co", SETS[0])):
        one = _run(g, algo, pipeline=1, **CASE)
        _assert_same(_run(g, algo, **CASE), one)  # the default: 32 trials per call


def test_pipeline_is_the_default_for_small_batches_only():
    assert pipeline_width(1, 1, 0) == 32
    assert pipeline_width(2, 1, 0) == 16
    assert pipeline_width(3, 1, 0) == 10
    assert pipeline_width(4, 1, 0) == 8
    # max_iterations: at most the power of two at or above it
    widths = [pipeline_width(1, 1, 0, max_iterations=K) for K in (1, 2, 5, 8, 9, 16, 17, 100)]
    assert widths == [1, 2, 8, 8, 16, 16, 32, 32]
    assert pipeline_width(2, 1, 0, max_iterations=100) == 16
    assert pipeline_width(1, 1, 5) == 1  # trajectories are saved per trial
    assert pipeline_width(8, 1, 0) == 1
    assert pipeline_width(2, 2, 0) == 1
    assert pipeline_width(1, 1, 0, checkpoint=True) == 1  # a checkpoint callback sees every trial


def test_the_pipelines_chunks_keep_its_slices_of_u_at_512_bytes():
    """README: 8 steps per chunk for 8 float64 runs, 2 for 32 (4 in float32)."""
    from jilc.engine.pipeline import pipeline_chunk
    from jilc.engine.thresholds import SLICE_BYTES

    st = prepare(ROBOT, ESTIMATE, SETS[0], ["bea"], dt=DT).st
    st32 = prepare(ROBOT, ESTIMATE, SETS[0], ["bea"], dt=DT, dtype="float32").st
    assert SLICE_BYTES == 512
    assert (pipeline_chunk(st, 8), pipeline_chunk(st, 32), pipeline_chunk(st32, 32)) == (8, 2, 4)
    assert pipeline_chunk(st, 1) == st.chunk == 16  # never more than the trial's own chunk


def test_the_pipelines_rows_stay_within_their_bytes():
    """README: a pipelined call's rows of u and positions take at most 1 GiB: 32 trials
    of one run (8 of 4 runs) up to dt = 1e-5, fewer below (3 trials of one run at 1e-6)."""
    def width(B, dt):
        st = prepare(ROBOT, ESTIMATE, jilc.stack_gains([SETS[0]] * B), ["bea"] * B, dt=dt).st
        return pipeline_width(B, 1, 0, row_bytes=row_bytes(st))

    assert (width(1, 1e-5), width(4, 1e-5), width(1, 1e-6)) == (32, 8, 3)
    assert width(1, 1e-5) * row_bytes(prepare(ROBOT, ESTIMATE, SETS[0], ["bea"], dt=1e-5).st) <= 2 ** 30


@pytest.mark.slow
def test_pipelined_run_resumes_from_a_checkpoint_with_the_same_results():
    gains, algos = jilc.stack_gains(SETS[:2]), ["ilc", "co"]
    case = dict(CASE, eps=CASE["eps"][1:])
    saved = []
    full = _run(gains, algos, pipeline=4, checkpoint=saved.append, **case)
    assert [int(s["next_k"]) for s in saved][:2] == [4, 8]  # one checkpoint per call of 4 trials
    # a run over before the resume: its last trial's positions come from a measuring rerun
    assert saved[1]["active"].tolist() == [False, True]
    for state in saved[:2]:
        _assert_same(_run(gains, algos, pipeline=4, resume_from=state, **case), full)


@pytest.mark.slow
def test_the_pipeline_records_the_last_trials_so_no_rerun_is_compiled():
    """Every run's last trial was in a pipelined call, which recorded its positions (equal
    to the loop's rerun's: the tests above compare q): no measuring trial is compiled."""
    from jilc.engine.iteration import batched_iteration

    kw = dict(dt=0.0125, max_iterations=5)  # a grid no other test compiles
    before = batched_iteration._cache_size()
    _run(jilc.stack_gains(SETS[:2]), ["bea", "co"], pipeline=4, **kw)
    assert batched_iteration._cache_size() == before
    # the loop (in lockstep: a run queue compiles one program per device), recording every trial
    _run(jilc.stack_gains(SETS[:2]), ["bea", "co"], pipeline=1, schedule="lockstep", **kw)
    assert batched_iteration._cache_size() == before + 1


def test_progress_is_reported_after_every_trial_and_nothing_recompiles():
    gains, algos = jilc.stack_gains(SETS[:2]), ["bea", "co"]
    _run(gains, algos, pipeline=4, max_iterations=6)  # warm
    before, seen = compile_count(), []
    _run(gains, algos, pipeline=4, max_iterations=6, eps=0.25, progress=lambda k, info: seen.append(k))
    assert seen == list(range(6))
    assert compile_count() == before


@pytest.mark.parametrize("kw,message", [
    (dict(pipeline=0), "pipeline: must be an integer >= 1, got 0"),
    (dict(pipeline=2, save_trajectories=10), "pipeline: 2 trials per call need one device and save_trajectories=0"),
])
def test_bad_pipeline_is_refused_naming_it(kw, message):
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)") + "$"):
        _run(SETS[0], "bea", max_iterations=2, **kw)


@pytest.mark.slow
def test_a_call_that_ends_early_keeps_u_where_no_trial_reached():
    """Every trial cut near its start: the pipelined loop ends after a few chunks, and
    beyond them each run keeps the u it had (u_k, learned everywhere by the first
    trials); a u taken from the steps the loop never computed would be 0 there."""
    gains, algos = jilc.stack_gains(SETS[:2]), ["bea", "bea"]
    saved = []
    _run(gains, algos, pipeline=1, max_iterations=6, eps=10.0, checkpoint=saved.append)
    state = saved[1]  # after 2 trials
    assert np.abs(state["u"][-10:]).min() > 0  # u_k is nonzero up to the last sample
    kw = dict(eps=0.01, max_iterations=6, resume_from=state)
    one = _run(gains, algos, pipeline=1, **kw)
    assert (one.stop_time[:, 2:] < 1.0).all()  # every trial after the resume is cut in its first 1 s of 6.3
    for P in (2, 4):
        _assert_same(_run(gains, algos, pipeline=P, **kw), one)
