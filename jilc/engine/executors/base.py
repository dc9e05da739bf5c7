"""The executor interface: one method, ``run(batch, state, ctx) -> Outcome``.

An executor is a strategy for running a prepared batch's ILC iterations (after
diffrax's adjoints: an object passed in, one method). It starts from a
:class:`~jilc.engine.state.LoopState` (u_0 = 0, or a checkpoint), fills it trial by
trial, and returns the final state with each run's last feed-forward and positions.
Its configuration (devices, trials per call, an inner executor) is fixed when
:func:`jilc.engine.planner.plan` builds it; what varies per call (the iteration limit,
the callbacks) is the :class:`Context`.

This module also holds what the executors share: :class:`OnDevices` (a batch placed
on its devices) and the per-trial callbacks (:func:`report`, :func:`save`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple, Protocol

import jax
import numpy as np

from ..batch import Batch, pad_samples
from ..iteration import batched_iteration
from ..parallel import DeviceLayout
from ..state import LoopState, trajectory_samples

__all__ = ["Context", "Outcome", "Executor", "OnDevices", "report", "due", "save", "select_runs"]


class Context(NamedTuple):
    """What one run of an executor needs besides the batch and its state."""

    K: int  # the most trials per run (max_iterations)
    traj_idx: np.ndarray | None  # (M,) sample indices of the saved trajectories; None: none saved
    T: float  # trial duration [s]
    progress: Callable | None  # callback(k, info) after every trial
    checkpoint: Callable | None  # callback(state dict) after every call (where its ``due(k)``, if any, is true)
    start: float  # time.perf_counter() when the run began

    @classmethod
    def of(cls, batch: Batch, options, start: float) -> "Context":
        """The context of ``batch`` run with ``options`` (:class:`jilc.engine.options.RunOptions`)."""
        return cls(K=int(options.max_iterations), traj_idx=trajectory_samples(batch.st.N, options.traj_every),
                   T=options.T, progress=options.progress, checkpoint=options.checkpoint, start=start)

    @property
    def saves_trajectories(self) -> bool:
        """Every trial's positions are kept (at ``traj_idx``)."""
        return self.traj_idx is not None


class Outcome(NamedTuple):
    """What an executor returns (B runs, N+1 samples, n joints)."""

    state: LoopState  # the final loop state
    u: np.ndarray  # (B, N+1, n) the feed-forward of each run's last trial
    q: np.ndarray  # (B, N+1, n) the positions of each run's last trial
    usage: object = None  # how the lanes were spent (:class:`~jilc.engine.executors.streaming.Usage`), if counted


class Executor(Protocol):
    """Runs a prepared batch's ILC iterations from a loop state."""

    def run(self, batch: Batch, state: LoopState, ctx: Context) -> Outcome:
        """Iterate ``batch`` from ``state`` until every run stops or ``ctx.K`` trials.

        Args:
          batch: the prepared batch.
          state: where to start (u_0 = 0, or a restored checkpoint).
          ctx: the iteration limit, the saved samples and the callbacks.

        Returns:
          :class:`Outcome`.
        """
        ...


class OnDevices:
    """A batch placed on ``shards`` devices (:class:`~jilc.engine.parallel.DeviceLayout`):
    its parameters there, and the moves of (samples, B) arrays between host and devices."""

    def __init__(self, batch: Batch, shards: int = 1, device=None):
        """``device``: the one device of an unsharded batch (default JAX's default device)."""
        st = batch.st
        self.st, self.B = st, len(batch.algorithms)
        self.layout = DeviceLayout(self.B, shards, device, itemsize=np.dtype(st.dtype).itemsize)
        self.p = self.layout.put_tree(batch.p)

    @property
    def mesh(self):
        """The mesh of a sharded batch, else None."""
        return self.layout.mesh

    def zeros(self) -> tuple:
        """n arrays (samples, B) of zeros on the devices."""
        return tuple(self.layout.zeros((self.st.samples, self.B), self.st.dtype) for _ in range(self.st.n))

    def feed_forward(self, state: LoopState) -> tuple:
        """u_k of ``state`` on the devices (u_0 = 0 where the state has none)."""
        if state.u is None:
            return self.zeros()
        n = self.st.n
        return tuple(self.layout.put(x, fill=0.0) for x in pad_samples(self.st, [state.u[:, :, i] for i in range(n)]))

    def mask(self, flags: np.ndarray):
        """A (B,) bool array of the runs on the devices (padding runs False)."""
        return self.layout.put(flags, fill=False)

    def host(self, xs) -> np.ndarray:
        """n device arrays (samples, B) -> one host array (B, N+1, n), a joint at a time."""
        N, n = self.st.N, self.st.n
        out = np.empty((self.B, N + 1, n))
        for i, x in enumerate(xs):
            out[:, :, i] = self.layout.take(x)[: N + 1].T
        return out

    def host_u(self, u) -> np.ndarray:
        """u on the devices -> (N+1, B, n) float64 on the host (a checkpoint's layout)."""
        return np.stack([np.asarray(self.layout.take(x)[: self.st.N + 1], np.float64) for x in u], axis=-1)

    def measure(self, u, iterations=None) -> np.ndarray:
        """The positions (B, N+1, n) of one measuring trial of every run with the
        feed-forward ``u`` (donated: take its host copy first); ``iterations`` (B,) each
        run's last trial index (its draws, with randomness, are that trial's)."""
        everyone = self.mask(np.ones((self.B,), bool))
        trial = None if iterations is None else self.trials(np.maximum(iterations, 0))
        _, _, _, q = batched_iteration(self.st, self.p, u, everyone, True, record=True, learn=False, mesh=self.mesh,
                                       trial=trial)
        return self.host(q)

    def trials(self, k):
        """Each run's trial index k (a number or (B,)) on the devices, for a batch with
        random draws (None without any: the program takes none)."""
        if not self.st.draws:
            return None
        return self.layout.put(np.broadcast_to(np.asarray(k, np.int32), (self.B,)).copy(), fill=0)


def report(progress, state: LoopState, k: int) -> None:
    """Call ``progress(k, info)`` (if any) after trial k, ``info`` of plain values."""
    if progress is not None:
        B = len(state.active)
        progress(k, dict(finished=int(B - state.active.sum()), total=B,
                         worst_error=float(np.nanmax(state.error_norm_max[:, k]))))


def due(checkpoint, k: int) -> bool:
    """Whether ``checkpoint`` (if any) takes the state after call ``k``: its ``due(k)``
    where it has one (the state, u's host copy first, is built only then), else always."""
    if checkpoint is None:
        return False
    ask = getattr(checkpoint, "due", None)
    return True if ask is None else bool(ask(k))


def save(checkpoint, state: LoopState, on: OnDevices, u) -> LoopState:
    """Hand ``checkpoint`` (if any, and :func:`due` at ``state.next_k``) the state with
    the host copy of u; returns that state."""
    if not due(checkpoint, state.next_k):
        return state
    state = state._replace(u=on.host_u(u))
    checkpoint(state.to_dict())
    return state


def take_runs(tree, idx):
    """The runs ``idx`` of every array leaf (batch axis last) of ``tree``, on the host."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[..., idx], tree)


def select_runs(batch: Batch, idx) -> Batch:
    """The prepared batch of the runs ``idx`` (its Static, and so its program, unchanged)."""
    pick = lambda x: np.asarray(x)[idx]
    return dataclasses.replace(
        batch, p=take_runs(batch.p, idx), algorithms=tuple(batch.algorithms[i] for i in idx),
        gains=type(batch.gains)(*[pick(m) for m in batch.gains]), eps=pick(batch.eps), mu=pick(batch.mu),
        q_min=pick(batch.q_min), q_max=pick(batch.q_max), disturbance_scale=pick(batch.disturbance_scale),
        placements=tuple(batch.placements[i] for i in idx) if batch.placements else batch.placements)
