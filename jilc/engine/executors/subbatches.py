"""Batches larger than memory: a sequence of sub-batches with the results of one call.

A wrapper around an inner executor (as brax wraps an environment): the batch runs as
``count`` sub-batches of ``size`` runs (a multiple of the inner executor's device
count; the last one padded with inactive copies of its last run), one after another,
each by the inner executor, so that every sub-batch runs the same compiled program.
The planner chooses the split (:func:`jilc.engine.planner.subbatches`,
:func:`jilc.engine.memory.plan_batch`). Every run of a batch is independent of the
others, so each run's results are those of one call, to rounding where the sub-batch
puts fewer runs on a device than one call would (XLA compiles each size apart;
tested). The host keeps the whole batch's loop state and its results' u and q; the
devices only the sub-batch being computed.

Progress: the ``progress`` callback sees ``finished`` and ``total`` over the whole
batch (the iteration ``k`` is the sub-batch's; ``info`` adds ``subbatch`` and
``subbatches``). Checkpoints: the state handed to ``checkpoint`` is the whole
batch's :class:`~jilc.engine.state.LoopState` (the finished sub-batches' final rows,
the current one's rows, the later ones' initial rows) with ``next_k`` of the current
sub-batch and two more keys, ``subbatch_start`` and ``subbatch_size``. Resuming from
it keeps that sub-batch size, skips the finished sub-batches (one measuring trial
each, for their positions q) and continues the current one at ``next_k``; a
checkpoint of a single call resumes in sub-batches too (all its runs are at one
iteration). Either ends with exactly the results of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..batch import Batch
from ..state import LoopState
from .base import Context, Executor, Outcome, select_runs

__all__ = ["SubBatches"]


@dataclasses.dataclass(frozen=True)
class SubBatches:
    """``count`` sub-batches of ``size`` runs, one after another, each run by ``inner``."""

    size: int  # runs per sub-batch (a multiple of the inner executor's devices)
    count: int  # sub-batches
    inner: Executor  # the executor of one sub-batch
    resumed_at: tuple | None = None  # (first run, runs) of a checkpoint's current sub-batch; None: all runs

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """See :class:`~jilc.engine.executors.base.Executor`."""
        st = batch.st
        B, N, n, b = len(batch.algorithms), st.N, st.n, self.size
        ck_start, ck_size = (0, B) if self.resumed_at is None else self.resumed_at
        whole = state
        if ctx.checkpoint is not None and whole.u is None:
            whole = whole._replace(u=np.zeros((N + 1, B, n)))  # u_0 = 0 of the runs not yet started
        u_all, q_all = np.empty((B, N + 1, n)), np.empty((B, N + 1, n))
        resume_k = whole.next_k  # of the checkpoint's current sub-batch (``whole.next_k`` follows the run)
        finished = 0  # runs of the sub-batches done
        for i in range(self.count):
            a = i * b
            rows = np.arange(a, min(a + b, B))
            real = len(rows)
            idx = np.concatenate([rows, np.full(b - real, rows[-1])])  # the last one padded: one program
            if a + real <= ck_start:  # finished before the checkpoint: only the measuring trial
                next_k = ctx.K
            elif a >= ck_start + ck_size:  # not started at the checkpoint
                next_k = 0
            elif ck_start <= a and a + real <= ck_start + ck_size:
                next_k = resume_k
            else:
                raise ValueError(f"resume_from: its sub-batch of runs {ck_start}..{ck_start + ck_size - 1} does not "
                                 f"align with sub-batches of {b} runs; the checkpoint is of another run")
            part = whole.runs(idx)._replace(next_k=next_k)
            part.active[real:] = False  # the padding runs never iterate

            def sub_progress(k, info, i=i, real=real, done=finished):
                ctx.progress(k, dict(info, finished=done + info["finished"] - (b - real), total=B,
                                     subbatch=i, subbatches=self.count))

            def sub_checkpoint(saved: dict, a=a, rows=rows, real=real):
                nonlocal whole
                whole.put_runs(LoopState(**{k: saved.get(k) for k in LoopState._fields}), rows, real)
                whole = whole._replace(next_k=int(saved["next_k"]))
                ctx.checkpoint({**whole.to_dict(), "subbatch_start": np.asarray(a), "subbatch_size": np.asarray(b)})

            if ctx.checkpoint is not None and hasattr(ctx.checkpoint, "due"):
                sub_checkpoint.due = ctx.checkpoint.due
            sub_ctx = ctx._replace(progress=None if ctx.progress is None else sub_progress,
                                   checkpoint=None if ctx.checkpoint is None else sub_checkpoint)
            part, u_final, q_last = self.inner.run(select_runs(batch, idx), part, sub_ctx)[:3]
            whole.put_runs(part._replace(u=None), rows, real)
            if whole.u is not None:
                whole.u[:, rows] = u_final[:real].transpose(1, 0, 2)
            u_all[rows], q_all[rows] = u_final[:real], q_last[:real]
            del u_final, q_last
            finished += real
        return Outcome(whole, u_all, q_all)
