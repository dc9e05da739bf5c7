"""A queue of runs streamed through a device batch of a few fixed widths ("lanes").

In lockstep every iteration runs all B lanes until the slowest run of the batch
stops: a run that met its goal at trial 10 of a batch whose slowest run needs 48
holds its lane for 38 trials of nothing. Streamed, the device batch has ``widths[0]``
lanes; between iterations the runs that stopped (goal met, diverged, or trial
``max_iterations``) leave their lane, their u and positions copied out, and pending
runs take the free lanes with u_0 = 0 (3.4), each run at its own iteration k. When the
queue is empty and the runs still iterating fit a smaller width of ``widths``, the
batch is compacted to it (one host round trip of u), so the tail of the slowest runs
does not occupy the first width's lanes. Each width is one compiled program of
:func:`~jilc.engine.iteration.batched_iteration`: the compiles are bounded by
``len(widths)`` (tested by :func:`~jilc.engine.iteration.compile_count`).

A run's trials read nothing of the other lanes (every lane's arithmetic is its own;
a stopped run is masked), so within one compiled program its results are those of
lockstep's, bit for bit (tested on a mixed batch; measured equal on the 2048-run grid
at dt = 1e-2 through 512 lanes). XLA compiles each width apart, though, and a
narrower program may round differently in the last bits; on the grid's unstable runs
that grew into other iteration counts (at dt = 1e-2, mu = 0.05, compacted to widths
128, 32 and 8: 25 of 2048 runs), so the planner streams through one width
(:func:`jilc.engine.planner.stream_lanes`).
Each trial records its positions on device: a run's last trial's positions leave
with its u, no measuring rerun.

Checkpoints: the :class:`~jilc.engine.state.LoopState` handed to ``checkpoint`` has
every run's own iteration in ``iterations`` (-1: not started) with ``active`` and its
u_k in ``u`` (a finished run's: its last trial's; a pending run's: 0), ``next_k`` the
least iteration of the runs in lanes, and ``streamed`` = 1. Resuming from it puts
each active run back in the queue at iteration ``iterations + 1`` with its u, and
each finished run through one trial of its final u (``last`` set: u kept, nothing
recorded) for its positions; the results are those of an uninterrupted run. A
lockstep checkpoint (every active run at ``next_k``) resumes the same way.

Progress: ``progress(k, info)`` after every call, ``k`` the furthest iteration a run
has reached, ``info`` the runs finished, their total and the worst error of the call.
The lane usage of the run is in :attr:`Outcome.usage` (:class:`Usage`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import deque
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from ..batch import Batch, pad_samples
from ..iteration import batched_iteration
from ..parallel import DeviceLayout
from ..state import LoopState
from .base import Context, Outcome, take_runs, due

__all__ = ["Streaming", "Usage"]


class Usage(NamedTuple):
    """How a run's device lanes were spent (every count in lane-trials or lane-samples)."""

    lane_trials: int  # lanes x calls (padding lanes included)
    run_trials: int  # trials of runs (what lockstep's useful lane-trials are)
    run_samples: int  # samples the runs' trials executed (their lanes over the call's chunks)
    cut_samples: int  # of those, samples after a run's trial was cut (j > j*)
    compactions: int  # times the batch moved to a smaller width
    width: int = 0  # lanes of the first width (padding lanes included)
    lane_samples: int = 0  # samples every lane executed (to the last run's chunk on its device), empty lanes included
    first_call_s: float = 0.0  # seconds of the first call (its compile included) up to its stats on the host
    calls_s: float = 0.0  # seconds of the other calls, each up to its stats on the host (the rest is host work)

    @property
    def utilisation(self) -> float:
        """Share of the lane-trials that were trials of a run."""
        return self.run_trials / max(1, self.lane_trials)

    @property
    def cut_share(self) -> float:
        """Share of the runs' executed samples spent after their trial was cut."""
        return self.cut_samples / max(1, self.run_samples)


@functools.partial(jax.jit, donate_argnums=0)
def _zero_lanes(u, fresh):
    """u with the lanes ``fresh`` (a (lanes,) bool) set to u_0 = 0."""
    return tuple(jnp.where(fresh, jnp.zeros((), x.dtype), x) for x in u)


@functools.partial(jax.jit, static_argnames="mesh")
def _lanes_of(xs, idx, mesh=None):
    """(samples, len(idx), n): the lanes ``idx`` of the n arrays ``xs`` (samples, lanes);
    sharded, ``idx`` holds each device's own local lanes, as many per device."""
    take = lambda *a: jnp.stack([x[:, a[-1]] for x in a[:-1]], axis=-1)
    if mesh is None:
        return take(*xs, idx)
    spec = PartitionSpec(None, "b")
    return jax.shard_map(take, mesh=mesh, in_specs=(spec,) * len(xs) + (PartitionSpec("b"),),
                         out_specs=PartitionSpec(None, "b", None), check_vma=False)(*xs, idx)


class _Lanes:
    """One width's device batch: its layout, the runs in its lanes, u and positions."""

    def __init__(self, st, width: int, shards: int, device):
        self.st, self.width = st, width
        self.layout = DeviceLayout(width, shards, device, itemsize=np.dtype(st.dtype).itemsize)
        self.run = np.full((width,), -1)  # the run in each lane (-1: empty)
        self.k = np.zeros((width,), np.int64)  # its next iteration
        self.measure = np.zeros((width,), bool)  # it only measures its final u (a resumed finished run)
        self.q = tuple(self.layout.zeros((st.samples, width), st.dtype) for _ in range(st.n))
        self.u = None
        self.p = None

    def put_u(self, u_host: np.ndarray) -> None:
        """u of every lane from the host, (N+1, width, n)."""
        n = self.st.n
        self.u = tuple(self.layout.put(x, fill=0.0) for x in pad_samples(self.st, [u_host[:, :, i] for i in range(n)]))

    def take(self, lanes: np.ndarray):
        """(len(lanes), N+1, n) u and positions of ``lanes`` on the host."""
        if not len(lanes):
            empty = np.empty((0, self.st.N + 1, self.st.n))
            return empty, empty
        idx, picked = self._local(lanes)
        both = np.asarray(_lanes_of(self.u + self.q, idx, mesh=self.layout.mesh))[: self.st.N + 1, picked]
        n = self.st.n
        both = both.transpose(1, 0, 2)
        return both[..., :n].astype(np.float64), both[..., n:].astype(np.float64)

    def take_grid(self, lanes: np.ndarray) -> np.ndarray:
        """(samples, len(lanes), n) u of ``lanes`` on the whole sample grid, in the
        device's dtype (the samples after N matter to the trial's last step)."""
        idx, picked = self._local(lanes)
        return np.asarray(_lanes_of(self.u, idx, mesh=self.layout.mesh))[:, picked]

    def put_grid(self, u_grid: np.ndarray) -> None:
        """u of every lane from the host, (samples, width, n) in the device's dtype."""
        self.u = tuple(self.layout.put(np.ascontiguousarray(u_grid[:, :, i]), fill=0.0) for i in range(self.st.n))

    def _local(self, lanes: np.ndarray):
        """Each device's local indices of ``lanes`` (as many per device, a power of two,
        padded with lane 0 of the device) and where ``lanes`` are in the gathered result."""
        devices = self.layout.devices
        share = self.layout.padded // devices
        dev, local = np.divmod(lanes, share)
        most = int(np.bincount(dev, minlength=devices).max())
        g = 1 << max(0, most - 1).bit_length()
        idx = np.zeros((devices, g), np.int32)
        picked = np.empty(len(lanes), np.int64)
        for d in range(devices):
            mine = np.flatnonzero(dev == d)
            idx[d, : len(mine)] = local[mine]
            picked[mine] = d * g + np.arange(len(mine))
        idx = idx.reshape(-1)
        if devices > 1:
            return jax.device_put(idx, NamedSharding(self.layout.mesh, PartitionSpec("b"))), picked
        return jnp.asarray(idx, device=self.layout.device), picked


@dataclasses.dataclass(frozen=True)
class Streaming:
    """Runs streamed through ``widths[0]`` lanes, compacted to the smaller ``widths``
    as the queue drains, over ``shards`` devices."""

    widths: tuple  # lanes of the device batch, largest first (each a multiple of shards)
    shards: int = 1  # devices the lanes are sharded over
    device: object = None  # the one device of an unsharded batch (None: JAX's default)

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """See :class:`~jilc.engine.executors.base.Executor`."""
        st, K = batch.st, ctx.K
        B, N, n = len(batch.algorithms), st.N, st.n
        s = state._replace(u=None)
        u_all, q_all = np.zeros((B, N + 1, n)), np.zeros((B, N + 1, n))
        resumed = state.u is not None
        if resumed:
            u_all[:] = state.u.transpose(1, 0, 2)
        started = s.iterations >= 0
        measure = ~s.active  # finished before a resume: one trial of the final u for the positions
        todo = np.flatnonzero(s.active | measure) if resumed else np.arange(B)
        todo = todo[(s.iterations[todo] + 1 < K) | measure[todo]]
        pending = deque(todo.tolist())
        next_k = np.where(s.active, s.iterations + 1, K - 1)
        lanes = _Lanes(st, self.widths[0], self.shards, self.device)
        lanes.put_u(np.zeros((N + 1, lanes.width, n)))
        counts = dict(lane_trials=0, run_trials=0, run_samples=0, cut_samples=0, compactions=0,
                      width=lanes.layout.padded, lane_samples=0, first_call_s=0.0, calls_s=0.0)
        steps, furthest = 0, int(s.iterations.max())
        C = st.chunk
        while True:
            lanes = self._refill(batch, lanes, pending, u_all, started, measure, next_k, counts)
            occupied = np.flatnonzero(lanes.run >= 0)
            if not len(occupied):
                break
            L = lanes.layout
            ran = lanes.run >= 0
            last = ran & ((lanes.k == K - 1) | lanes.measure)
            t_call = time.perf_counter()
            lanes.u, stats, goal, lanes.q = batched_iteration(st, lanes.p, lanes.u, L.put(ran, fill=False),
                                                              L.put(last, fill=False), record=True,
                                                              q_base=lanes.q, mesh=L.mesh)
            stats = jax.tree_util.tree_map(L.take, stats)
            goal = L.take(goal)
            counts["calls_s" if steps else "first_call_s"] += time.perf_counter() - t_call
            steps += 1
            # the usage: the call ran its chunks up to the last run alive on each device
            j_star = np.minimum(stats.j_star, N + 1)
            share = L.padded // L.devices
            for d in range(L.devices):
                mine = occupied[(occupied >= d * share) & (occupied < (d + 1) * share)]
                if len(mine):
                    ran_samples = min(st.samples, -(-int(j_star[mine].max()) // C) * C)
                    counts["run_samples"] += ran_samples * len(mine)
                    counts["lane_samples"] += ran_samples * share
                    counts["cut_samples"] += int(np.sum(ran_samples - np.minimum(j_star[mine], ran_samples)))
            counts["lane_trials"] += L.padded
            counts["run_trials"] += len(occupied)
            runs = lanes.run[occupied]
            learning = ~lanes.measure[occupied]
            if learning.any():
                sel = occupied[learning]
                s.record_runs(runs[learning], lanes.k[sel], jax.tree_util.tree_map(lambda x: x[..., sel], stats),
                              goal[sel], st, ctx.T)
                furthest = max(furthest, int(lanes.k[sel].max()))
            started[runs] = True
            done = occupied[~learning | goal[occupied] | np.asarray(stats.diverged)[occupied]
                            | (lanes.k[occupied] == K - 1)]
            lanes.k[occupied] += 1
            next_k[runs] = lanes.k[occupied]
            u_done, q_done = lanes.take(done)
            u_all[lanes.run[done]], q_all[lanes.run[done]] = u_done, q_done
            lanes.run[done] = -1
            if ctx.progress is not None:
                ctx.progress(furthest, dict(finished=int(B - len(pending) - int(np.sum(lanes.run >= 0))), total=B,
                                            worst_error=float(np.nanmax(stats.error_norm_max[occupied]))))
            if due(ctx.checkpoint, steps):
                ctx.checkpoint(self._saved(s, lanes, u_all, next_k))
        return Outcome(s._replace(next_k=furthest + 1), u_all, q_all, Usage(**counts))

    def _refill(self, batch, lanes: _Lanes, pending: deque, u_all, started, measure, next_k, counts) -> _Lanes:
        """The lanes after the free ones took pending runs, or compacted to a smaller width."""
        st, n = batch.st, batch.st.n
        occupied = np.flatnonzero(lanes.run >= 0)
        smaller = [w for w in self.widths if w < lanes.width and len(occupied) <= w]
        if not pending and smaller and len(occupied):
            new = _Lanes(st, min(smaller), self.shards, self.device)  # the least width that holds them
            u_keep = lanes.take_grid(occupied)
            m = len(occupied)
            new.run[:m], new.k[:m], new.measure[:m] = lanes.run[occupied], lanes.k[occupied], lanes.measure[occupied]
            u_grid = np.zeros((st.samples, new.width, n), u_keep.dtype)
            u_grid[:, :m] = u_keep
            new.put_grid(u_grid)
            new.p = new.layout.put_tree(take_runs(batch.p, np.maximum(new.run, new.run[0])))
            counts["compactions"] += 1
            return new
        free = np.flatnonzero(lanes.run < 0)
        if not (pending and len(free)) and lanes.p is not None:
            return lanes
        fill = free[: len(pending)]
        runs = np.array([pending.popleft() for _ in range(len(fill))], np.int64)
        lanes.run[fill] = runs
        lanes.k[fill] = next_k[runs] if len(runs) else 0
        lanes.measure[fill] = measure[runs] if len(runs) else False
        if len(runs) and (started[runs].any() or measure[runs].any()):  # resumed runs bring their u
            keep = np.flatnonzero(lanes.run >= 0)
            keep = keep[~np.isin(keep, fill)]
            u_grid = np.zeros((st.samples, lanes.width, n), np.dtype(st.dtype))
            if len(keep) and lanes.u is not None:
                u_grid[:, keep] = lanes.take_grid(keep)
            u_grid[: st.N + 1, fill] = u_all[runs].transpose(1, 0, 2)  # a checkpoint's u: N+1 samples
            lanes.put_grid(u_grid)
        else:
            fresh = np.zeros((lanes.width,), bool)
            fresh[fill] = True
            lanes.u = _zero_lanes(lanes.u, lanes.layout.put(fresh, fill=False))
        first = lanes.run[lanes.run >= 0][0] if (lanes.run >= 0).any() else 0
        lanes.p = lanes.layout.put_tree(take_runs(batch.p, np.where(lanes.run >= 0, lanes.run, first)))
        return lanes

    def _saved(self, s: LoopState, lanes: _Lanes, u_all: np.ndarray, next_k: np.ndarray) -> dict:
        """The checkpoint of the stream (see the module doc): every run's u_k."""
        u = u_all.copy()
        occupied = np.flatnonzero(lanes.run >= 0)
        if len(occupied):
            u[lanes.run[occupied]] = lanes.take(occupied)[0]
        pending = s.active & (s.iterations < 0)
        u[pending] = 0.0
        in_lanes = next_k[lanes.run[occupied]] if len(occupied) else np.asarray([s.iterations.max() + 1])
        return {**s._replace(u=u.transpose(1, 0, 2), next_k=int(in_lanes.min())).to_dict(),
                "streamed": np.asarray(1)}
