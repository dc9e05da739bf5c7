"""One trial per compiled call for the whole batch, on one device or sharded.

The runs iterate in lockstep: each call runs trial k of every active run. With
``shards`` > 1 the batch axis is sharded over that many devices (the same executor:
:class:`~jilc.engine.parallel.DeviceLayout` pads and places the batch, and
:func:`~jilc.engine.iteration.batched_iteration` maps each device's trial over its
own runs), so one class serves one device and a mesh.

The positions of each run's last trial: with saved trajectories every trial brings
its positions to the host; with ``record`` (a small grid) every trial records them on
device, each run's column keeping its latest trial's; otherwise one measuring trial
at the end reruns the last feed-forward (a second compiled program).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..batch import Batch
from ..iteration import batched_iteration
from ..state import LoopState
from .base import Context, OnDevices, Outcome, report, save

__all__ = ["Lockstep"]


@dataclasses.dataclass(frozen=True)
class Lockstep:
    """Trial k of every active run per call, over ``shards`` devices."""

    shards: int = 1  # devices the batch axis is sharded over (1: one device)
    record: bool = False  # every trial records its positions on device (no measuring rerun)
    device: object = None  # the one device of an unsharded batch (None: JAX's default)

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """See :class:`~jilc.engine.executors.base.Executor`."""
        st = batch.st
        on = OnDevices(batch, self.shards, self.device)
        u = on.feed_forward(state)
        saves = ctx.saves_trajectories
        keep = self.record and not saves  # each run's latest trial's positions, on device
        q_dev = on.zeros() if keep else None
        recorded = np.zeros((on.B,), bool)  # the run's last trial so far was recorded
        s, k = state, state.next_k
        while k < ctx.K and s.active.any():
            ran = s.active
            u, stats, goal, q_k = batched_iteration(st, on.p, u, on.mask(ran), k == ctx.K - 1, record=saves or keep,
                                                    q_base=q_dev, mesh=on.mesh, trial=on.trials(k))
            if keep:
                q_dev, recorded = q_k, recorded | ran
            stats = jax.tree_util.tree_map(on.layout.take, stats)
            s = s.record(k, stats, on.layout.take(goal), st, ctx.T, ctx.traj_idx, on.host(q_k) if saves else None)
            report(ctx.progress, s, k)
            s = save(ctx.checkpoint, s, on, u)
            k = s.next_k
        u_final = on.host(u)
        if saves:
            return Outcome(s, u_final, s.q_last)
        # every run's last trial was recorded by the call that ran it (a sub-batch's
        # padding runs never run one: their positions are not used)
        if keep and np.all(recorded | (s.iterations < 0)):
            return Outcome(s, u_final, on.host(q_dev))
        del q_dev
        return Outcome(s, u_final, on.measure(u, s.iterations))  # u is donated to it; its host copy is u_final
