"""The planner's choices (jilc.engine.planner.plan) by hand-checkable cases: the
batch size, the devices, a checkpoint, a resume, several processes, an accelerator,
the memory budget and the grid -> which executor, configured how."""

from __future__ import annotations

import math

import jax
import pytest

import jilc
from jilc.engine import planner
from jilc.engine.batch import prepare
from jilc.engine.executors import Lockstep, Pipelined, RunQueue, SubBatches
from jilc.engine.memory import Available, device_bytes, host_bytes
from jilc.engine.options import RunOptions
from jilc.engine.planner import Machine, plan

DT = 1e-2
N = round(2 * math.pi / DT)
PLENTY = Available(shared=2 ** 40)
CPU2 = Machine(devices=2, processes=1, cpu=True, memory=PLENTY)  # this suite's two host devices
FIRST = jax.local_devices()[0]  # the run queue's one device
SETS = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]


def _batch(B: int, dt: float = DT):
    gains = jilc.stack_gains([SETS[b % 3] for b in range(B)])
    return prepare(jilc.paper_robot(), jilc.paper_estimate(), gains, ["bea", "co"] * (B // 2) + ["bea"] * (B % 2),
                   dt=dt)


BATCHES = {B: _batch(B) for B in (1, 2, 4, 6, 9)}


def _plan(B: int, machine: Machine = CPU2, **options):
    return plan(BATCHES[B], RunOptions(**options), machine)


def test_small_batches_are_pipelined_on_one_device():
    # PIPELINE_RUNS // B trials per call, at most the power of two at or above max_iterations
    assert _plan(1) == Pipelined(32)
    assert _plan(1, max_iterations=5) == Pipelined(8)
    assert _plan(2, devices=1) == Pipelined(16)  # one device given: no run queue
    assert _plan(4, devices=1) == Pipelined(8)
    assert _plan(6, devices=1, pipeline=4) == Pipelined(4)  # asked for


def test_a_few_runs_per_cpu_device_run_as_a_queue():
    # 2 .. QUEUE_RUNS x 2 runs: a worker per device, each run alone on the first device
    for B in (2, 4, 6):
        assert _plan(B) == RunQueue(2, Lockstep(1, record=True, device=FIRST)), B
    assert _plan(1) != _plan(2)  # one run is pipelined, not queued


def test_larger_batches_and_what_excludes_a_queue_run_in_lockstep():
    sharded = Lockstep(2, record=True)
    assert _plan(9) == sharded  # more than QUEUE_RUNS per device
    assert _plan(6, schedule="lockstep") == sharded  # from SHARD_BATCH runs: every device
    assert _plan(4, schedule="lockstep") == Pipelined(8)  # below it: one device, pipelined
    assert _plan(6, checkpoint=print) == sharded  # a checkpoint sees every trial of the batch
    assert _plan(4, checkpoint=print) == Lockstep(1, record=True)  # and no pipeline either
    assert _plan(6, resume_from={"next_k": 3}) == sharded  # a single call's checkpoint
    assert _plan(6, machine=CPU2._replace(cpu=False)) == sharded  # an accelerator: lockstep
    assert _plan(2, machine=CPU2._replace(cpu=False)) == Pipelined(16)
    two = CPU2._replace(processes=2)  # a multi-process run: every device of every process
    assert _plan(6, machine=two) == sharded and _plan(1, machine=two) == Lockstep(2, record=True)


def test_saved_trajectories_run_one_trial_per_call_and_record_on_device():
    assert _plan(1, save_trajectories=10) == Lockstep(1, record=True)
    assert _plan(9, save_trajectories=10) == Lockstep(2, record=True)


def test_a_large_grid_is_measured_by_a_rerun_instead_of_recorded():
    """RECORD_GRID_BYTES: 8 runs at dt = 1e-5 record every trial, 9 do not."""
    assert plan(_batch(9, 1e-5), RunOptions(), CPU2) == Lockstep(2, record=False)
    assert plan(_batch(9, 1e-5), RunOptions(save_trajectories=1000), CPU2) == Lockstep(2, record=True)


def test_a_batch_over_the_memory_budget_runs_in_sub_batches():
    K = 100
    room_for_two = Available(shared=host_bytes(6, N, 3, K) + device_bytes(2, N, 3))
    small = CPU2._replace(memory=room_for_two)
    # the queue's workers are the devices the sub-batches are sharded over
    assert _plan(6, machine=small) == SubBatches(2, 3, Lockstep(2, record=True))
    assert _plan(6, machine=small, devices=1) == SubBatches(2, 3, Lockstep(1, record=True))
    # the same split when several processes agree on the least memory (one process here)
    assert _plan(6, machine=small._replace(processes=2)) == SubBatches(2, 3, Lockstep(2, record=True))
    # a split run's checkpoint keeps its sub-batches and says which one was running
    resumed = dict(next_k=2, subbatch_start=2, subbatch_size=2)
    assert _plan(6, resume_from=resumed) == SubBatches(2, 3, Lockstep(2, record=True), resumed_at=(2, 2))


def test_the_machine_is_this_process():
    m = Machine.current()
    assert (m.devices, m.processes, m.cpu) == (len(jax.devices()), 1, True)
    assert Machine.current("5M").memory == Available(shared=5 * 2 ** 20, forced=True)


@pytest.mark.parametrize("options,machine,message", [
    (dict(max_iterations=0), CPU2, "max_iterations: must be an integer >= 1, got 0"),
    (dict(save_trajectories=-1), CPU2, "save_trajectories: must be >= 0, got -1"),
    (dict(devices=3), CPU2, r"devices: must be an integer in \[1, 2\], got 3"),
    (dict(devices=1), CPU2._replace(processes=2), "devices: a run of 2 processes uses all their 2 devices, got 1"),
    (dict(schedule="async"), CPU2, "schedule: must be one of .* got 'async'"),
    (dict(schedule="queue", checkpoint=print), CPU2, "schedule: 'queue' takes no checkpoint"),
    (dict(pipeline=0), CPU2, "pipeline: must be an integer >= 1, got 0"),
    (dict(pipeline=2, save_trajectories=5), CPU2, "pipeline: 2 trials per call need one device"),
    (dict(pipeline=2, devices=2), CPU2, "pipeline: 2 trials per call need one device"),
])
def test_bad_options_are_refused_naming_them(options, machine, message):
    with pytest.raises(ValueError, match="^" + message):
        _plan(6, machine, **options)
