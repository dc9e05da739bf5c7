"""The host side of the iteration loop: :class:`LoopState` and the result it becomes.

Every executor (:mod:`jilc.engine.executors`) fills a :class:`LoopState` as trials
finish; it saves itself to a dict of arrays (a checkpoint) and restores from one, and
:func:`final_result` turns the final state into the :class:`~jilc.engine.result.IlcResult`.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from .batch import Batch, Static
from .result import IlcResult

__all__ = ["LoopState", "trajectory_samples", "final_result"]


def trajectory_samples(N: int, traj_every: int) -> np.ndarray | None:
    """The samples of N+1 at which every trial's positions are saved: every
    ``traj_every``-th (0: None, none saved)."""
    return np.arange(0, N + 1, traj_every) if traj_every else None


def _excursions(h: np.ndarray, dt_eff: float) -> dict:
    """Per-trial excursion histories (B, K, 6) as named arrays: how far [rad], how long
    [s] and which joint (-1: never outside), for the hypercylinder and the box."""
    out = {}
    for r, region in enumerate(("cylinder", "box")):
        out[f"{region}_excess"] = h[..., 3 * r]
        out[f"{region}_time"] = h[..., 3 * r + 1] * dt_eff
        out[f"{region}_joint"] = np.where(np.isnan(h[..., 3 * r + 2]), -1, h[..., 3 * r + 2]).astype(np.int64)
    return out


class LoopState(NamedTuple):
    """The host side of the iteration loop (B runs, K trials at most, n joints, N+1 samples).

    The arrays are filled in place as iterations finish; ``next_k`` and ``u`` are
    replaced. ``to_dict`` / ``from_dict`` are the checkpoint format.
    """

    next_k: int  # the next iteration to run
    u: np.ndarray | None  # (N+1, B, n) u_k of the next trial (host copy, for checkpoints); None = u_0 = 0
    active: np.ndarray  # (B,) bool: the run still iterates
    stop_time: np.ndarray  # (B, K) T_k [s]
    cut: np.ndarray  # (B, K) bool
    stop_joint: np.ndarray  # (B, K) int, -1 if not cut
    max_abs_error: np.ndarray  # (B, K, n)
    error_norm_max: np.ndarray  # (B, K)
    iterations: np.ndarray  # (B,) int, k of the last trial
    converged: np.ndarray  # (B,) bool
    diverged: np.ndarray  # (B,) bool
    excursion: np.ndarray | None = None  # (B, K, 6): cylinder (excess, samples, joint), box (same)
    q_last: np.ndarray | None = None  # (B, N+1, n) with saved trajectories
    traj: np.ndarray | None = None  # (B, K, M, n) with saved trajectories
    saturated: np.ndarray | None = None  # (B, K) time [s] some joint's command was beyond its limit
    cg_residual: np.ndarray | None = None  # (B, K) the norm-optimal update's CG relative residual (docs/laws.md)

    @staticmethod
    def shapes(B: int, N: int, n: int, K: int, M: int = 0) -> dict:
        """The shape of every array field (``q_last`` and ``traj`` only when M > 0)."""
        shapes = dict(u=(N + 1, B, n), active=(B,), stop_time=(B, K), cut=(B, K), stop_joint=(B, K),
                      max_abs_error=(B, K, n), error_norm_max=(B, K), iterations=(B,),
                      converged=(B,), diverged=(B,), excursion=(B, K, 6))
        if M:
            shapes.update(q_last=(B, N + 1, n), traj=(B, K, M, n))
        return shapes

    @classmethod
    def initial(cls, B: int, N: int, n: int, K: int, M: int = 0) -> "LoopState":
        """Before trial 0: u_0 = 0 (3.4), every run active, histories NaN-padded."""
        return cls(
            next_k=0, u=None, active=np.ones((B,), bool),
            stop_time=np.full((B, K), np.nan), cut=np.zeros((B, K), bool),
            stop_joint=np.full((B, K), -1, np.int64), max_abs_error=np.full((B, K, n), np.nan),
            error_norm_max=np.full((B, K), np.nan), iterations=np.full((B,), -1, np.int64),
            converged=np.zeros((B,), bool), diverged=np.zeros((B,), bool),
            excursion=np.full((B, K, 6), np.nan),
            q_last=np.zeros((B, N + 1, n)) if M else None,
            traj=np.full((B, K, M, n), np.nan) if M else None,
            saturated=np.full((B, K), np.nan),
            cg_residual=np.full((B, K), np.nan),
        )

    def to_dict(self) -> dict:
        """The state as a dict of NumPy arrays (absent fields left out)."""
        return {k: np.asarray(v) for k, v in self._asdict().items() if v is not None}

    @classmethod
    def from_dict(cls, state: dict, B: int, N: int, n: int, K: int, M: int = 0) -> "LoopState":
        """A copy of a saved state, checked to fit this run."""
        fields = {"next_k": int(np.asarray(state["next_k"]))}
        for key, shape in cls.shapes(B, N, n, K, M).items():
            if key not in state or np.shape(state[key]) != shape:
                got = np.shape(state[key]) if key in state else "missing"
                raise ValueError(f"resume_from.{key}: shape {got} does not fit this run "
                                 f"(expected {shape}); the checkpoint is of another config")
            fields[key] = np.array(state[key])
        # the time saturated (docs/robust.md): absent from a checkpoint written before it existed
        fields["saturated"] = (np.array(state["saturated"]) if np.shape(state.get("saturated")) == (B, K)
                               else np.full((B, K), np.nan))
        fields["cg_residual"] = (np.array(state["cg_residual"]) if np.shape(state.get("cg_residual")) == (B, K)
                                 else np.full((B, K), np.nan))
        return cls(**fields)

    def runs(self, idx) -> "LoopState":
        """The state of the runs ``idx`` (copies), ``u`` (N+1, B, n) included."""
        fields = {}
        for key, value in self._asdict().items():
            if key == "next_k" or value is None:
                fields[key] = value
            else:
                fields[key] = value[:, idx] if key == "u" else value[idx]
        return type(self)(**fields)

    def put_runs(self, part: "LoopState", rows, real: int) -> None:
        """Write the first ``real`` runs of the state ``part`` into this one at ``rows``
        (in place; ``next_k`` is left as it is)."""
        for key, value in part._asdict().items():
            target = getattr(self, key)
            if key == "next_k" or value is None or target is None:
                continue
            if key == "u":
                target[:, rows] = value[:, :real]
            else:
                target[rows] = value[:real]

    def record(self, k: int, stats, goal, st: Static, T: float, traj_idx=None, q_k=None) -> "LoopState":
        """Enter trial k's statistics (host arrays) for the runs that were active.

        ``q_k`` (B, N+1, n) are the trial's recorded positions when trajectories are
        saved. Returns the state for iteration k + 1.
        """
        idx = np.flatnonzero(self.active)
        j_star, div, cut = stats.j_star, np.asarray(stats.diverged), stats.j_star <= st.N
        self.stop_time[idx, k] = np.where(cut[idx], j_star[idx] * st.dt_eff, T)  # T_k
        self.cut[idx, k] = cut[idx] & ~div[idx]
        self.stop_joint[idx, k] = np.asarray(stats.stop_joint)[idx]
        self.max_abs_error[idx, k] = np.asarray(stats.max_abs_error).T[idx]
        self.error_norm_max[idx, k] = np.asarray(stats.error_norm_max)[idx]
        self.excursion[idx, k] = np.stack([np.asarray(x, np.float64) for x in (*stats.cylinder, *stats.box)],
                                          axis=-1)[idx]
        if q_k is not None:
            self.q_last[idx] = q_k[idx]
            self.traj[idx, k] = q_k[idx][:, traj_idx]
        if self.saturated is not None:  # a batch with torque limits (engine/loop.py)
            self.saturated[idx, k] = np.asarray(stats.saturated, np.float64)[idx] * st.dt_eff
        if self.cg_residual is not None and getattr(stats, "cg_residual", None) is not None:  # norm-optimal runs
            self.cg_residual[idx, k] = np.asarray(stats.cg_residual, np.float64)[idx]
        self.iterations[idx] = k
        self.converged[:] |= goal
        self.diverged[:] |= div & self.active
        return self._replace(next_k=k + 1, active=self.active & ~goal & ~div)

    def record_runs(self, runs: np.ndarray, ks: np.ndarray, stats, goal, st: Static, T: float) -> None:
        """Enter one trial of each of ``runs`` (its iteration ``ks``), in place: the
        streamed queue's :meth:`record`, every run at its own iteration. ``stats`` and
        ``goal`` are host arrays of these runs only (batch axis last, as the trial's)."""
        j_star, div = np.asarray(stats.j_star), np.asarray(stats.diverged)
        cut = j_star <= st.N
        self.stop_time[runs, ks] = np.where(cut, j_star * st.dt_eff, T)  # T_k
        self.cut[runs, ks] = cut & ~div
        self.stop_joint[runs, ks] = np.asarray(stats.stop_joint)
        self.max_abs_error[runs, ks] = np.asarray(stats.max_abs_error).T
        self.error_norm_max[runs, ks] = np.asarray(stats.error_norm_max)
        self.excursion[runs, ks] = np.stack([np.asarray(x, np.float64) for x in (*stats.cylinder, *stats.box)],
                                            axis=-1)
        self.iterations[runs] = ks
        self.converged[runs] |= goal
        self.diverged[runs] |= div
        self.active[runs] &= ~goal & ~div


def final_result(batch: Batch, s: LoopState, u_final, q_last, traj_idx, start: float) -> IlcResult:
    """The :class:`IlcResult` of a batch from its final loop state.

    Args:
      batch: the prepared batch.
      s: its final :class:`LoopState`.
      u_final, q_last: (B, N+1, n) feed-forward and positions of each run's last trial.
      traj_idx: the sample indices of saved trajectories, or None.
      start: ``time.perf_counter()`` when the run began (for ``wall_time``).

    Returns:
      :class:`IlcResult`.
    """
    st, K_run = batch.st, int(s.iterations.max()) + 1
    return IlcResult(
        algorithm=tuple(batch.algorithms), iterations=s.iterations, trials=s.iterations + 1,
        converged=s.converged, diverged=s.diverged,
        stop_time=s.stop_time[:, :K_run], cut=s.cut[:, :K_run], stop_joint=s.stop_joint[:, :K_run],
        max_abs_error=s.max_abs_error[:, :K_run], error_norm_max=s.error_norm_max[:, :K_run],
        excursion=_excursions(s.excursion[:, :K_run], st.dt_eff),
        placement=tuple(batch.placements),
        u=u_final, q=q_last, t=np.arange(st.N + 1) * st.dt_eff,
        traj=None if s.traj is None else s.traj[:, :K_run],
        traj_t=None if traj_idx is None else traj_idx * st.dt_eff,
        gains=batch.gains, eps=batch.eps, mu=batch.mu, q_min=batch.q_min, q_max=batch.q_max,
        disturbance_scale=batch.disturbance_scale, dt=st.dt_eff, substeps=st.substeps,
        wall_time=time.perf_counter() - start,
        saturated_time=None if s.saturated is None else s.saturated[:, :K_run],
        cg_residual=None if s.cg_residual is None else s.cg_residual[:, :K_run],
    )
