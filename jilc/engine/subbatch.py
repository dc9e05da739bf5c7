"""Batches larger than memory: a sequence of sub-batches with the results of one call.

:func:`jilc.run_ilc` asks :func:`plan_run` how its batch fits
(:func:`jilc.engine.memory.plan_batch`). A batch whose device part does not fit runs
here as sub-batches of one size (a multiple of the device count; the last one padded
with inactive copies of its last run), one after another, so that every sub-batch
runs the same compiled program. Every run of a batch is independent of the others,
so each run's results are those of one call, to rounding where the sub-batch puts
fewer runs on a device than one call would (XLA compiles each size apart; tested).
The host keeps
the whole batch's loop state and its results' u and q; the devices only the
sub-batch being computed.

Progress: the ``progress`` callback sees ``finished`` and ``total`` over the whole
batch (the iteration ``k`` is the sub-batch's; ``info`` adds ``subbatch`` and
``subbatches``). Checkpoints: the state handed to ``checkpoint`` is the whole
batch's :class:`~jilc.engine.loop.LoopState` (the finished sub-batches' final rows,
the current one's rows, the later ones' initial rows) with ``next_k`` of the current
sub-batch and two more keys, ``subbatch_start`` and ``subbatch_size``. Resuming from
it keeps that sub-batch size, skips the finished sub-batches (one measuring trial
each, for their positions q) and continues the current one at ``next_k``; a
checkpoint of a single call resumes in sub-batches too (all its runs are at one
iteration). Either ends with exactly the results of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from . import distributed
from .memory import Available, Plan, available, plan_batch

__all__ = ["plan_run", "run_subbatches"]


def plan_run(B: int, N: int, n: int, K: int, M: int, *, devices: int, checkpoint: bool, resume_from,
             memory_budget=None) -> Plan:
    """How ``run_ilc`` runs a batch: one call, or sub-batches. Every process of a
    multi-process run gets the same plan (the least memory of any process counts)."""
    have = available(memory_budget)
    if distributed.process_count() > 1:
        have = Available(*distributed.agree_min(list(have[:3])), forced=have.forced)
    size = None
    if resume_from is not None and "subbatch_size" in resume_from:
        size = int(np.asarray(resume_from["subbatch_size"]))
    return plan_batch(B, N, n, K, M, devices=devices, checkpoint=checkpoint, have=have, size=size)


def _take_runs(tree, idx):
    """The runs ``idx`` of every array leaf (batch axis last) of ``tree``, on the host."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[..., idx], tree)


def _sub_batch(batch, idx):
    """The prepared batch of the runs ``idx`` (its Static, and so its program, unchanged)."""
    pick = lambda x: np.asarray(x)[idx]
    return dataclasses.replace(
        batch, p=_take_runs(batch.p, idx), algorithms=tuple(batch.algorithms[i] for i in idx),
        gains=type(batch.gains)(*[pick(m) for m in batch.gains]), eps=pick(batch.eps), mu=pick(batch.mu),
        q_min=pick(batch.q_min), q_max=pick(batch.q_max), disturbance_scale=pick(batch.disturbance_scale),
        placements=tuple(batch.placements[i] for i in idx) if batch.placements else batch.placements)


def _rows(state, idx):
    """The loop state of the runs ``idx`` (copies), ``u`` (N+1, B, n) included."""
    fields = {}
    for key, value in state._asdict().items():
        if key == "next_k" or value is None:
            fields[key] = value
        else:
            fields[key] = value[:, idx] if key == "u" else value[idx]
    return type(state)(**fields)


def _put_rows(whole, part, rows, real: int) -> None:
    """Write the first ``real`` runs of the state ``part`` into ``whole`` at ``rows``."""
    for key, value in part._asdict().items():
        target = getattr(whole, key)
        if key == "next_k" or value is None or target is None:
            continue
        if key == "u":
            target[:, rows] = value[:, :real]
        else:
            target[rows] = value[:real]


def run_subbatches(batch, plan: Plan, *, K: int, traj_idx, T: float, progress, checkpoint, resume_from,
                   devices: int, start: float, record: bool = False):
    """Run a prepared batch as ``plan.count`` sub-batches of ``plan.size`` runs; one IlcResult.
    ``record``: every trial records its positions (the whole batch's choice)."""
    from .loop import LoopState, _loop, _result

    st = batch.st
    B, N, n, b = len(batch.algorithms), st.N, st.n, plan.size
    M = 0 if traj_idx is None else len(traj_idx)
    if resume_from is None:
        whole, ck_start, ck_size = LoopState.initial(B, N, n, K, M), 0, B
    else:
        whole = LoopState.from_dict(resume_from, B, N, n, K, M)
        ck_start = int(np.asarray(resume_from.get("subbatch_start", 0)))
        ck_size = int(np.asarray(resume_from.get("subbatch_size", B)))
    if checkpoint is not None and whole.u is None:
        whole = whole._replace(u=np.zeros((N + 1, B, n)))  # u_0 = 0 of the runs not yet started
    u_all, q_all = np.empty((B, N + 1, n)), np.empty((B, N + 1, n))
    resume_k = whole.next_k  # of the checkpoint's current sub-batch (``whole.next_k`` follows the run)
    finished = 0  # runs of the sub-batches done
    for i in range(plan.count):
        a = i * b
        rows = np.arange(a, min(a + b, B))
        real = len(rows)
        idx = np.concatenate([rows, np.full(b - real, rows[-1])])  # the last one padded: one program
        if a + real <= ck_start:  # finished before the checkpoint: only the measuring trial
            next_k = K
        elif a >= ck_start + ck_size:  # not started at the checkpoint
            next_k = 0
        elif ck_start <= a and a + real <= ck_start + ck_size:
            next_k = resume_k
        else:
            raise ValueError(f"resume_from: its sub-batch of runs {ck_start}..{ck_start + ck_size - 1} does not "
                             f"align with sub-batches of {b} runs; the checkpoint is of another run")
        part = _rows(whole, idx)._replace(next_k=next_k)
        part.active[real:] = False  # the padding runs never iterate

        def sub_progress(k, info, i=i, real=real, done=finished):
            progress(k, dict(info, finished=done + info["finished"] - (b - real), total=B,
                             subbatch=i, subbatches=plan.count))

        def sub_checkpoint(state: dict, a=a, rows=rows, real=real):
            nonlocal whole
            _put_rows(whole, LoopState(**{k: state.get(k) for k in LoopState._fields}), rows, real)
            whole = whole._replace(next_k=int(state["next_k"]))
            checkpoint({**whole.to_dict(), "subbatch_start": np.asarray(a), "subbatch_size": np.asarray(b)})

        part, u_final, q_last = _loop(_sub_batch(batch, idx), part, K=K, traj_idx=traj_idx, T=T,
                                      progress=None if progress is None else sub_progress,
                                      checkpoint=None if checkpoint is None else sub_checkpoint, devices=devices,
                                      record=record)
        _put_rows(whole, part._replace(u=None), rows, real)
        if whole.u is not None:
            whole.u[:, rows] = u_final[:real].transpose(1, 0, 2)
        u_all[rows], q_all[rows] = u_final[:real], q_last[:real]
        del u_final, q_last
        finished += real
    return _result(batch, whole, u_all, q_all, traj_idx, start)
