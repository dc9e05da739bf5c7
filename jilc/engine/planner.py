"""The one place where a batch's execution is chosen: :func:`plan` -> an executor.

For a prepared batch, its :class:`~jilc.engine.options.RunOptions` and the
:class:`Machine` (devices, processes, backend, memory), the planner decides, in this
order:

1. the ``shards``: devices the batch axis is sharded over in lockstep
   (:func:`shards`: all of them from ``SHARD_BATCH`` runs, else one);
2. the schedule: lockstep, or a run queue of ``workers`` threads (:func:`schedule`:
   a few runs per device on several CPU devices), and a lockstep batch's lanes
   streamed (:func:`streams`: from ``STREAM_BATCH`` runs, the runs that stopped
   leaving their lanes to pending runs);
3. the trials per compiled call (:func:`pipeline_width`: ``PIPELINE_RUNS // B`` for
   small batches on one device);
4. the sub-batches, when the batch does not fit in memory (:func:`subbatches`; every
   process of a multi-process run agrees on the least memory);
5. whether every trial records its positions on device
   (:func:`jilc.engine.memory.records_every_trial`).

The bounds are in :mod:`jilc.engine.thresholds`. The bench times the executor that
:func:`plan` returns (``python -m jilc.bench``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from . import distributed
from .batch import Batch, Static, check_positive_int
from .components.laws import trial_level
from .executors import Executor, Lockstep, Pipelined, RunQueue, Streaming, SubBatches
from .memory import Available, Plan, available, plan_batch, records_every_trial
from .options import SCHEDULES, RunOptions
from .state import trajectory_samples
from .thresholds import (PIPELINE_BATCH, PIPELINE_BYTES, PIPELINE_RUNS, QUEUE_RUNS, RECORD_GRID_BYTES,
                         SHARD_BATCH, STREAM_BATCH, STREAM_LANES)

__all__ = ["Machine", "plan", "shards", "queue_workers", "schedule", "streams", "stream_lanes", "pipeline_width", "row_bytes", "subbatches"]


class Machine(NamedTuple):
    """What the planner needs to know of where the batch runs."""

    devices: int  # devices of every process (jax.device_count())
    processes: int  # processes of the run (jax.process_count())
    cpu: bool  # the devices are host CPU devices
    memory: Available  # what this process may use

    @classmethod
    def current(cls, memory_budget=None) -> "Machine":
        """This process's machine; ``memory_budget`` as :func:`jilc.engine.memory.available`."""
        return cls(devices=jax.device_count(), processes=jax.process_count(), cpu=jax.default_backend() == "cpu",
                   memory=available(memory_budget))


def shards(B: int, devices, machine: Machine) -> int:
    """Devices a lockstep batch of B runs is sharded over: ``devices``, else all of
    them from ``SHARD_BATCH`` runs and one below. A multi-process run always uses every
    device of every process (each process feeds its own), so there ``devices`` may only
    be None or that count."""
    if machine.processes > 1:
        if devices is not None and devices != machine.devices:
            raise ValueError(f"devices: a run of {machine.processes} processes uses all their {machine.devices} "
                             f"devices, got {devices!r}")
        return machine.devices
    if devices is None:
        return machine.devices if B >= SHARD_BATCH else 1
    if isinstance(devices, bool) or not (isinstance(devices, (int, np.integer)) and 1 <= devices <= machine.devices):
        raise ValueError(f"devices: must be an integer in [1, {machine.devices}], got {devices!r}")
    return int(devices)


def queue_workers(n_shards: int, devices, machine: Machine) -> int:
    """Workers of a run queue: one per device, of every device unless ``devices`` is
    given (a batch too small to shard too), ``n_shards`` of a multi-process run."""
    return n_shards if devices is not None or machine.processes > 1 else machine.devices


def schedule(asked, B: int, workers: int, *, multiprocess: bool, checkpoint: bool, resumed: bool, pipeline,
             cpu: bool = True) -> str:
    """How a batch of B runs runs: "lockstep" (one program for the whole batch, every
    run at the same iteration) or "queue" (each run its own loop, ``workers`` threads:
    :class:`~jilc.engine.executors.RunQueue`). ``asked`` None chooses: the queue for
    2 <= B <= QUEUE_RUNS x workers on several ``cpu`` devices of one process, with no
    checkpoint callback, no resumed state and no pipeline asked for."""
    if asked is None:
        small = 2 <= B <= QUEUE_RUNS * workers
        plain = not (multiprocess or checkpoint or resumed) and pipeline in (None, 1)
        return "queue" if cpu and workers > 1 and small and plain else "lockstep"
    if asked not in SCHEDULES:
        raise ValueError(f"schedule: must be one of {SCHEDULES} or None, got {asked!r}")
    if asked == "queue":
        if multiprocess:
            raise ValueError("schedule: 'queue' runs in one process; a multi-process run is 'lockstep'")
        if checkpoint or resumed:
            raise ValueError("schedule: 'queue' takes no checkpoint and no resume_from (its runs are at "
                             "different iterations)")
        if pipeline not in (None, 1):
            raise ValueError(f"schedule: 'queue' runs one trial per call, got pipeline={pipeline!r}")
    return asked


def streams(asked, B: int, *, multiprocess: bool, traj: bool, pipeline, streamed: bool, split: bool,
            per_trial: bool = False) -> bool:
    """Whether a batch that :func:`schedule` runs in "lockstep" streams its lanes
    (:class:`~jilc.engine.executors.Streaming`): ``asked`` "stream", a ``streamed``
    checkpoint to resume, or ``asked`` None for at least ``STREAM_BATCH`` runs in one
    process, with no saved trajectories (``traj``), no pipeline asked for and no
    sub-batches (``split``: the batch does not fit, or a sub-batch checkpoint), and no
    component that needs each run's own trial index or per-trial outputs the stream does not
    carry (``per_trial``: random draws, an encoder, a digital controller, torque limits, a
    trial-level law)."""
    if streamed and asked not in (None, "stream"):
        raise ValueError(f"schedule: a streamed checkpoint (resume_from, its runs at different iterations) "
                         f"resumes with schedule None or 'stream', got {asked!r}")
    if asked == "stream" or streamed:
        for bad, why in ((multiprocess, "runs in one process"), (traj, "saves no trajectories (save_trajectories=0)"),
                         (pipeline not in (None, 1), f"runs one trial per call, got pipeline={pipeline!r}"),
                         (split, "needs the batch in memory (no sub-batches)"),
                         (per_trial, "runs the ideal arm with a per-sample law (no draws, encoder, digital "
                                     "controller, torque limit or trial-level law)")):
            if bad:
                raise ValueError(f"schedule: 'stream' {why}")
        return True
    plain = not (multiprocess or traj or split or per_trial) and pipeline in (None, 1)
    return asked is None and plain and B >= STREAM_BATCH


def stream_lanes(B: int, st: Static, devices: int) -> int:
    """Lanes of a streamed batch of B runs: ``STREAM_LANES``, at most B and at most as
    many as a recorded grid of positions of ``RECORD_GRID_BYTES`` holds (the stream
    records every trial), rounded up to a multiple of ``devices``. One width only: a
    smaller width at the tail is another compiled program, whose last bits differ
    (executors/streaming.py)."""
    grid_run = st.samples * st.n * np.dtype(st.dtype).itemsize
    lanes = max(1, min(B, STREAM_LANES, RECORD_GRID_BYTES // grid_run))
    return -(-lanes // devices) * devices


def pipeline_width(B: int, devices: int, traj_every: int, checkpoint: bool = False, row_bytes: int = 0,
                   max_iterations: int | None = None) -> int:
    """Trials per compiled call by default: PIPELINE_RUNS // B for a batch of at most
    PIPELINE_BATCH runs on one device, with no saved trajectories (``traj_every`` 0)
    and no checkpoint callback (which then sees every trial); otherwise 1 (larger
    batches fill the kernels by themselves). At most PIPELINE_BYTES // (B row_bytes),
    ``row_bytes`` being the bytes of one run's 2n rows on the sample grid, and at most
    the power of two at or above ``max_iterations``: so max_iterations changes the
    compiled program only across powers of two (a run that stops early discards the
    rest of its last call)."""
    if B > PIPELINE_BATCH or devices > 1 or traj_every or checkpoint:
        return 1
    P = PIPELINE_RUNS // B
    if row_bytes:
        P = min(P, PIPELINE_BYTES // (B * row_bytes))
    if max_iterations is not None:
        P = min(P, 1 << max(0, max_iterations - 1).bit_length())
    return max(1, P)


def row_bytes(st: Static) -> int:
    """Bytes of one run's u and positions (2n rows) on the sample grid, at st's dtype."""
    return 2 * st.n * st.samples * np.dtype(st.dtype).itemsize


def subbatches(B: int, N: int, n: int, K: int, M: int, *, devices: int, checkpoint: bool, resume_from,
               machine: Machine) -> Plan:
    """How the batch fits: one call, or sub-batches (:func:`jilc.engine.memory.plan_batch`).
    Every process of a multi-process run gets the same plan (the least memory of any
    process counts: every process calls this once per run)."""
    have = machine.memory
    if machine.processes > 1:
        have = Available(*distributed.agree_min(list(have[:3])), forced=have.forced)
    size = None
    if resume_from is not None and "subbatch_size" in resume_from:
        size = int(np.asarray(resume_from["subbatch_size"]))
    return plan_batch(B, N, n, K, M, devices=devices, checkpoint=checkpoint, have=have, size=size)


def _resumed_at(resume_from) -> tuple | None:
    """(first run, runs) of a split run's checkpoint's current sub-batch, None for a
    single call's checkpoint (every run at its ``next_k``) or none."""
    if resume_from is None or "subbatch_size" not in resume_from:
        return None
    return (int(np.asarray(resume_from.get("subbatch_start", 0))), int(np.asarray(resume_from["subbatch_size"])))


def plan(batch: Batch, options: RunOptions, machine: Machine | None = None) -> Executor:
    """The executor that runs ``batch`` with ``options`` on ``machine`` (default this
    process's, :meth:`Machine.current`); checks the loop's options.

    Args:
      batch: the prepared batch.
      options: the run's options.
      machine: where it runs.

    Returns:
      a :class:`~jilc.engine.executors.Lockstep`, :class:`~jilc.engine.executors.Pipelined`,
      :class:`~jilc.engine.executors.RunQueue`, :class:`~jilc.engine.executors.Streaming` or
      :class:`~jilc.engine.executors.SubBatches`.
    """
    K = check_positive_int(options.max_iterations, "max_iterations")
    traj_every = options.traj_every
    if traj_every < 0:
        raise ValueError(f"save_trajectories: must be >= 0, got {options.save_trajectories!r}")
    machine = Machine.current(options.memory_budget) if machine is None else machine
    st, B = batch.st, len(batch.algorithms)
    idx = trajectory_samples(st.N, traj_every)
    M = 0 if idx is None else len(idx)
    checkpoint, resume = options.checkpoint is not None, options.resume_from
    multiprocess = machine.processes > 1
    n_shards = shards(B, options.devices, machine)
    workers = queue_workers(n_shards, options.devices, machine)
    how = schedule(options.schedule, B, workers, multiprocess=multiprocess, checkpoint=checkpoint,
                   resumed=resume is not None, pipeline=options.pipeline, cpu=machine.cpu)
    used = workers if how == "queue" else n_shards  # the devices the batch's calls run on
    P = (pipeline_width(B, used, traj_every, checkpoint, row_bytes(st), K) if options.pipeline is None
         else check_positive_int(options.pipeline, "pipeline"))
    if st.q_order:  # Q(u_{k+1}) needs the whole grid of u_{k+1} before trial k + 1 starts
        if options.pipeline not in (None, 1):
            raise ValueError(f"pipeline: the Q filter (q_cutoff) runs one trial per call, got pipeline={P}")
        P = 1
    if trial_level(st.laws):  # so does a trial-level law's step (gradient, norm-optimal)
        if options.pipeline not in (None, 1):
            raise ValueError(f"pipeline: a trial-level law (law) runs one trial per call, got pipeline={P}")
        P = 1
    if st.draws or st.sensor.offline or st.timing.digital:  # the real arm (docs/robust.md): one trial per call
        if options.pipeline not in (None, 1):
            raise ValueError(f"pipeline: a batch with random draws or an encoder runs one trial per call, got pipeline={P}")
        P = 1
    if P > 1 and (traj_every or used > 1):
        raise ValueError(f"pipeline: {P} trials per call need one device and save_trajectories=0")
    split = subbatches(B, st.N, st.n, K, M, devices=used, checkpoint=checkpoint, resume_from=resume,
                       machine=machine)
    record = records_every_trial(B, st.N, st.n, M)  # the whole batch's choice, as the split counts it
    streamed = resume is not None and "streamed" in resume
    if how != "queue" and streams(options.schedule, B, multiprocess=multiprocess, traj=bool(traj_every),
                                  pipeline=options.pipeline, streamed=streamed,
                                  split=split.count > 1 or _resumed_at(resume) is not None,
                                  per_trial=bool(st.draws or st.sensor.offline or st.timing.digital
                                                 or st.actuator.limits or trial_level(st.laws))):
        return Streaming((stream_lanes(B, st, used),), used)
    if how == "queue" and split.count == 1:
        # every worker calls the one program on one device (compiled once)
        return RunQueue(workers, Lockstep(1, record, device=jax.local_devices()[0]))
    if split.count > 1 or _resumed_at(resume) is not None:
        return SubBatches(split.size, split.count, Lockstep(used, record), resumed_at=_resumed_at(resume))
    if P > 1:
        return Pipelined(P)
    return Lockstep(used, record)
