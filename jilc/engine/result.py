"""The result of a batch of ILC runs: :class:`IlcResult`, plain NumPy arrays."""

from __future__ import annotations

import dataclasses

import numpy as np

from .gains import Gains

__all__ = ["IlcResult"]


@dataclasses.dataclass(frozen=True)
class IlcResult:
    """Results of a batch of ILC runs as NumPy arrays (B runs, K trials at most, n joints).

    Per-iteration arrays have K = the largest number of trials any run made; entries
    past a run's own ``trials`` are padding: NaN for floats, -1 for integers, False
    for flags. ``iterations[b]`` is the index k of run b's last trial: the trial that
    met the goal when ``converged[b]``.

    Attributes:
      algorithm: (B,) str, "bea", "co" or "ilc".
      iterations: (B,) int, the index k of each run's last trial.
      trials: (B,) int, iterations + 1.
      converged: (B,) bool, the last trial met the goal.
      diverged: (B,) bool.
      stop_time: (B, K) T_k [s].
      cut: (B, K) bool, the trial was stopped by the constraint.
      stop_joint: (B, K) int, the joint that cut the trial (0-based), -1 if none.
      max_abs_error: (B, K, n) max_j |e_i(t_j)| over the measured samples.
      error_norm_max: (B, K) max_j ||e(t_j)||_2 over the measured samples.
      excursion: per-trial (B, K) arrays ``{cylinder,box}_{excess [rad], time [s],
        joint (-1: none)}`` outside the eps-hypercylinder and the CO box.
      u: (B, N+1, n) the feed-forward of each run's last trial.
      q: (B, N+1, n) the sampled positions of the last trial (frozen after j*).
      t: (N+1,) the sample times.
      traj: (B, K, M, n) the positions of every trial at ``traj_t``, if saved, else None.
      traj_t: (M,) the times of ``traj``, or None.
      gains: :class:`Gains` of (B, n, n) matrices.
      eps: (B,) BEA radius.
      mu: (B,) accuracy goal.
      q_min: (B, n) lower bounds of the CO box.
      q_max: (B, n) upper bounds of the CO box.
      disturbance_scale: (B,) factor on the disturbance.
      placement: (B,) str, where each run's disturbance enters.
      dt: the effective sample step T / N [s].
      substeps: RK4 steps per sample.
      wall_time: seconds spent in :func:`jilc.run_ilc`.
      saturated_time: (B, K) per trial, the time [s] some joint's command was beyond
        its torque limit (docs/robust.md); None without limits.
      cg_residual: (B, K) per trial, the norm-optimal update's conjugate gradients'
        relative residual (docs/laws.md), NaN for the runs of other laws; None without
        a norm-optimal run.
      lanes: a streamed batch's lane usage (:class:`jilc.engine.executors.Usage` as a
        dict, with its ``utilisation`` and ``cut_share``); None for other executors.
    """

    algorithm: tuple  # (B,) str
    iterations: np.ndarray  # (B,) int
    trials: np.ndarray  # (B,) int, = iterations + 1
    converged: np.ndarray  # (B,) bool
    diverged: np.ndarray  # (B,) bool
    stop_time: np.ndarray  # (B, K) T_k [s]
    cut: np.ndarray  # (B, K) bool, trial stopped by the constraint
    stop_joint: np.ndarray  # (B, K) int, joint that cut the trial (0-based), -1 if none
    max_abs_error: np.ndarray  # (B, K, n) max_j |e_i(t_j)| over the measured samples
    error_norm_max: np.ndarray  # (B, K) max_j ||e(t_j)||_2 over the measured samples
    excursion: dict  # per-trial (B, K) arrays {cylinder,box}_{excess [rad], time [s], joint (-1: none)}
    u: np.ndarray  # (B, N+1, n) feed-forward of each run's last trial
    q: np.ndarray  # (B, N+1, n) sampled positions of the last trial (frozen after j*)
    t: np.ndarray  # (N+1,) sample times
    traj: np.ndarray | None  # (B, K, M, n) positions of every trial at traj_t, if saved
    traj_t: np.ndarray | None  # (M,)
    gains: Gains  # (B, n, n) each
    eps: np.ndarray  # (B,)
    mu: np.ndarray  # (B,)
    q_min: np.ndarray  # (B, n)
    q_max: np.ndarray  # (B, n)
    disturbance_scale: np.ndarray  # (B,)
    placement: tuple  # (B,) str, where each run's disturbance enters
    dt: float  # effective sample step T / N
    substeps: int
    wall_time: float  # seconds spent in run_ilc
    saturated_time: np.ndarray | None = None  # (B, K) time [s] a command was beyond its limit
    cg_residual: np.ndarray | None = None  # (B, K) the norm-optimal update's CG relative residual, NaN: other laws
    lanes: dict | None = None  # a streamed batch's lane usage (executors/streaming.py Usage, and its shares)

    @property
    def batch(self) -> int:
        return len(self.algorithm)

    @property
    def cut_trials(self) -> np.ndarray:
        """(B,) number of cut trials of each run."""
        return self.cut.sum(axis=1)

    @property
    def final_max_abs_error(self) -> np.ndarray:
        """(B, n) max |e_i| of each run's last trial."""
        return self.max_abs_error[np.arange(self.batch), self.iterations]

    def worst_excursion(self, region: str) -> dict:
        """Each run's worst excursion over all its trials outside ``region`` ("cylinder":
        ||e|| >= eps; "box": the CO box): ``excess`` [rad] (0: never outside), ``time``
        [s] (the longest time outside in one trial), ``joint`` and ``trial`` of the
        worst sample (-1: never outside)."""
        excess = np.nan_to_num(self.excursion[f"{region}_excess"], nan=-np.inf)
        joint = self.excursion[f"{region}_joint"]
        trial = np.argmax(np.where(joint >= 0, excess, -np.inf), axis=1)
        rows = np.arange(self.batch)
        outside = (joint >= 0).any(axis=1)
        return dict(excess=np.where(outside, excess[rows, trial], 0.0),
                    time=np.nan_to_num(self.excursion[f"{region}_time"]).max(axis=1),
                    joint=np.where(outside, joint[rows, trial], -1),
                    trial=np.where(outside, trial, -1))

    def table(self, labels=None) -> list:
        """One dict per run with plain Python values (for printing or a DataFrame).

        The columns are those of ``summary.csv`` (:func:`jilc.results.rows.table_rows`);
        ``labels`` names each run's gain set (default: the paper set its gains equal, else "custom").
        """
        from ..results.rows import run_records, table_rows

        return table_rows(run_records(self, labels))
