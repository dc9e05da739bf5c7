"""Batches larger than memory (jilc.engine.subbatch): a batch whose device part does
not fit runs as sub-batches of one size, with the results of one call to rounding,
one progress sequence over the whole batch, and checkpoints that resume (within the
split run bit for bit, and from a single call's checkpoint to rounding) to the same
results. The plan of jilc.engine.memory is checked, without running anything, in
tests/test_memory.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jilc
from jilc.engine.memory import Available, device_bytes, host_bytes, plan_batch
from tests.distributed_worker import arrays, case


def _copy(state: dict) -> dict:
    return {k: np.array(v) for k, v in state.items()}  # the loop fills its arrays in place


def _same(a, b, rtol=0.0):
    """Every IlcResult array equal; with ``rtol`` the floats to that relative tolerance
    (the integers and flags still equal)."""
    A, B = arrays(a), arrays(b)
    assert sorted(A) == sorted(B)
    for key in A:
        if rtol and np.asarray(A[key]).dtype.kind == "f":
            np.testing.assert_allclose(B[key], A[key], rtol=rtol, atol=1e-12, err_msg=key)
        else:
            np.testing.assert_array_equal(B[key], A[key], err_msg=key)


# One call of 6 runs (2 devices, 3 runs each) and sub-batches of 2 (one device) are
# compiled for different batch sizes per device, each into one kernel
# (engine/runtime.py), which rounds differently; the sub-batched runs and their
# resumes share their programs and agree bit for bit.
ROUNDING = 1e-12


@pytest.mark.slow
def test_a_batch_over_budget_runs_in_sub_batches_with_the_results_of_one_call():
    robot, estimate, gains, algos, kw = case()  # 6 runs, 126 samples, 4 iterations
    B, N, K = len(algos), int(round(2 * math.pi / kw["dt"])), kw["max_iterations"]
    budget = host_bytes(B, N, 3, K, checkpoint=True) + device_bytes(2, N, 3)  # room for 2 runs on the device
    assert plan_batch(B, N, 3, K, checkpoint=True, have=Available(shared=budget)) == (2, 3)

    single = []
    one = jilc.run_ilc(robot, estimate, gains, algos, checkpoint=lambda s: single.append(_copy(s)), **kw)
    seen, states = [], []
    split = jilc.run_ilc(robot, estimate, gains, algos, memory_budget=budget,
                         progress=lambda k, info: seen.append(info),
                         checkpoint=lambda s: states.append(_copy(s)), **kw)
    _same(one, split, rtol=ROUNDING)
    # one progress sequence over the whole batch, sub-batch after sub-batch
    assert {i["total"] for i in seen} == {B} and seen[-1]["finished"] == B
    assert [i["subbatch"] for i in seen] == sorted(i["subbatch"] for i in seen) and seen[-1]["subbatches"] == 3
    assert all(a["finished"] <= b["finished"] for a, b in zip(seen, seen[1:]))
    # the checkpoints are of the whole batch, and resume to the same results
    assert {int(s["subbatch_size"]) for s in states} == {2} and states[-1]["u"].shape == (N + 1, B, 3)
    middle = next(s for s in states if int(s["subbatch_start"]) == 2)
    _same(split, jilc.run_ilc(robot, estimate, gains, algos, memory_budget=budget, resume_from=middle, **kw))
    # a single call's checkpoint resumes in sub-batches (every run is at its iteration)
    _same(one, jilc.run_ilc(robot, estimate, gains, algos, memory_budget=budget, resume_from=single[1], **kw),
          rtol=ROUNDING)
