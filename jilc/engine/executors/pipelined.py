"""P consecutive trials per compiled call (engine/pipeline.py), on one device.

Each call runs trials k .. k+P-1 of every active run, each one sample behind the
previous; the results are those of one trial per call. A run that stops inside a
call discards the rest of it. Progress is reported after every trial, a checkpoint
after every call. The call records the positions of each run whose last trial it
ran; a run already over before a resume gets them from one measuring trial.
Trajectories are not saved (the planner refuses them with P > 1).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..batch import Batch
from ..pipeline import pipelined_iterations
from ..state import LoopState
from .base import Context, OnDevices, Outcome, report, save

__all__ = ["Pipelined"]


@dataclasses.dataclass(frozen=True)
class Pipelined:
    """``width`` trials of every active run per call, one device."""

    width: int  # P, trials per compiled call
    device: object = None  # the device (None: JAX's default)

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """See :class:`~jilc.engine.executors.base.Executor`."""
        st, P = batch.st, self.width
        on = OnDevices(batch, 1, self.device)
        u = on.feed_forward(state)
        q_last = np.zeros((on.B, st.N + 1, st.n))  # the positions of each run's last trial, as the calls record them
        recorded = np.zeros((on.B,), bool)
        s, k = state, state.next_k
        while k < ctx.K and s.active.any():
            u, stats, goal, q_call, ended = pipelined_iterations(st, P, on.p, u, on.mask(s.active), ctx.K - k)
            stats, goal, ended = jax.tree_util.tree_map(np.asarray, (stats, goal, ended))
            if ended.any():
                q_last[ended] = on.host(q_call)[ended]
                recorded |= ended
            del q_call
            for q in range(min(P, ctx.K - k)):  # the trials after a run's last are discarded
                if not s.active.any():
                    break
                s = s.record(k + q, jax.tree_util.tree_map(lambda x: x[q], stats), goal[q], st, ctx.T)
                report(ctx.progress, s, k + q)
            s = save(ctx.checkpoint, s, on, u)
            k = s.next_k
        u_final = on.host(u)
        if np.all(recorded | (s.iterations < 0)):
            return Outcome(s, u_final, q_last)
        return Outcome(s, u_final, on.measure(u, s.iterations))  # u is donated to it; its host copy is u_final
