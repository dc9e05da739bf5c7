"""A small batch as a run queue: each run its own ILC loop, run concurrently.

Sharded over the devices, a batch runs its iterations in lockstep: each device's
trial lasts until the last of its runs stops, and every run the device holds costs
its lane, whether its trial was cut, its ILC run has finished or not. For a few runs
per device the trial loop is one scalar kernel (:mod:`jilc.engine.runtime`) whose
cost grows with the runs it holds, so that lockstep costs what it wastes. A run queue
wastes none of it: each of ``workers`` threads takes the next run from the queue and
runs that run's whole ILC loop with the ``inner`` executor (one run, one trial per
call), the other workers meanwhile running other runs. XLA's CPU client runs
concurrent calls on its own threads, a one-kernel trial loop on one core each, so
all the workers call one program on one device (the inner executor's): it is
compiled once (one per device would compile once per device).

Every run of a batch is independent of the others, so each run's results are those
it has in any batch, to rounding (XLA compiles a batch of one run apart from one of
several; tested). The planner chooses the queue for a few runs per device on several
CPU devices of one process (:func:`jilc.engine.planner.schedule`).

Progress: the callback sees the furthest iteration any run has reached, the runs
finished and the worst error of the runs' latest trials; it is called from the
worker threads, one call at a time.
"""

from __future__ import annotations

import dataclasses
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait

import jax
import numpy as np

from ..batch import Batch
from ..state import LoopState
from .base import Context, Executor, Outcome, select_runs

__all__ = ["RunQueue"]


class _Stopped(Exception):
    """A worker's run ends early: the queue stops."""


class _Progress:
    """The batch's progress over its runs' loops (see the module doc)."""

    def __init__(self, callback, B: int):
        self.callback, self.B = callback, B
        self.lock = threading.Lock()
        self.k = -1
        self.finished = np.zeros((B,), bool)
        self.worst = np.full((B,), np.nan)

    def of_run(self, b: int):
        def report(k, info):
            with self.lock:
                self.k = max(self.k, k)
                self.finished[b] = info["finished"] == info["total"]
                self.worst[b] = info["worst_error"]
                self.callback(self.k, dict(finished=int(self.finished.sum()), total=self.B,
                                           worst_error=float(np.nanmax(self.worst))))
        return report


@dataclasses.dataclass(frozen=True)
class RunQueue:
    """``workers`` threads, each running one run at a time with ``inner``; no checkpoints."""

    workers: int  # threads running runs at once
    inner: Executor  # the executor of each run alone (one device, one trial per call)

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """See :class:`~jilc.engine.executors.base.Executor` (``ctx.checkpoint`` is not called)."""
        st = batch.st
        B, N, n = len(batch.algorithms), st.N, st.n
        u_all, q_all = np.empty((B, N + 1, n)), np.empty((B, N + 1, n))
        progress = None if ctx.progress is None else _Progress(ctx.progress, B)
        todo, lock, stop = iter(range(B)), threading.Lock(), threading.Event()

        def after_trial(b: int):
            """The run's progress callback: the batch's progress, and the end of the run
            once the queue stops (an error elsewhere, an interrupt)."""
            of_run = None if progress is None else progress.of_run(b)

            def call(k, info):
                if stop.is_set():
                    raise _Stopped
                if of_run is not None:
                    of_run(k, info)
            return call

        def one_run(b: int) -> None:
            part, u_final, q_last = self.inner.run(select_runs(batch, [b]), state.runs([b]),
                                                   ctx._replace(progress=after_trial(b), checkpoint=None))[:3]
            state.put_runs(part._replace(u=None), [b], 1)
            u_all[b], q_all[b] = u_final[0], q_last[0]

        def worker() -> None:
            with jax.enable_x64(True):  # run_ilc's setting, which is per thread
                try:
                    while not stop.is_set():
                        with lock:
                            b = next(todo, None)
                        if b is None:
                            return
                        one_run(b)
                except _Stopped:
                    return
                except BaseException:
                    stop.set()  # the other workers end after their current trial
                    raise

        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="jilc-run-queue")
        futures = [pool.submit(worker) for _ in range(self.workers)]
        try:
            done, _ = wait(futures, return_when=FIRST_EXCEPTION)
            for f in done:
                f.result()  # the first error of a worker, raised here
        except BaseException:  # that error, or an interrupt of the caller's wait
            stop.set()
            raise
        finally:
            pool.shutdown(wait=True)
        return Outcome(state, u_all, q_all)
