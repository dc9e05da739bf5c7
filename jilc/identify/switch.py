"""ILC that switches its learning operator to an identified estimate after trial m
(docs/model.md#11-identification-of-the-learning-operator).

1. The batch runs with the given estimate Ahat_0 (:func:`jilc.run_ilc`, uninterrupted:
   the run without the switch); its checkpoint after trial m - 1 (u_m and the
   histories) is kept, and so is every u_k, k < m.
2. Trials 0..m-1 of every run are re-simulated (:func:`trial_samples`) and their
   measured samples pooled into one window: the runs of a batch are trials on the
   same robot, all made before trial m of any run.
3. :func:`jilc.identify` fits the estimate Ahat_1 to the window (prior Ahat_0).
4. The batch resumes from that checkpoint with Ahat_1 as the estimate: from trial m on
   the feedback (3.1) and the learning law (3.2) use it. ``run_ilc``'s ``resume_from``
   checks only that the state fits the batch's shapes, so this is its public API; the
   iteration counts are those of the whole run, trials 0..m-1 included.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..engine.gains import Gains
from ..engine.loop import run_ilc
from ..engine.result import IlcResult
from ..model.contraction import contraction_factor
from ..model.robot import Robot, robot_batch_size
from .fit import Identification, check_noise, identify
from .trials import trial_samples, window

__all__ = ["SwitchResult", "run_with_identification"]


class SwitchResult(NamedTuple):
    """Runs without and with the switch to the identified estimate after trial m."""

    trials: int  # m
    identification: Identification  # the fit (its .estimate is Ahat_1)
    without: IlcResult  # Ahat_0 throughout
    switched: IlcResult  # Ahat_0 for trials 0..m-1, Ahat_1 from trial m on
    rho_before: float  # rho of (2.4) with Ahat_0
    rho_after: float  # rho with Ahat_1


def _stop_samples(res: IlcResult, k: int) -> np.ndarray:
    """j* of trial k per run (N + 1 for a trial that ran to T; 0 for a run without trial k
    or whose trial k diverged: nothing of it is used)."""
    N = res.q.shape[1] - 1
    stop = res.stop_time[:, k]
    ran = np.isfinite(stop) & ~(res.diverged & (res.iterations == k))
    j = np.where(res.cut[:, k], np.rint(np.nan_to_num(stop) / res.dt).astype(np.int64), N + 1)
    return np.where(ran, j, 0)


def run_with_identification(robot: Robot, estimate: Robot, gains: Gains, algorithm, *, trials: int,
                            repetitive: bool = True, friction: bool = False, noise: float = 0.0, acceleration_noise: float = 0.0,
                            seed: int = 0, rho: bool = True, rho_kwargs: dict | None = None,
                            **run_kwargs) -> SwitchResult:
    """Run the batch twice: with ``estimate`` throughout, and switched to the estimate
    identified from the first ``trials`` trials (module docstring).

    Args:
      robot, estimate: the true robot and Ahat_0 (one each, not batches).
      gains, algorithm, run_kwargs: as :func:`jilc.run_ilc` (not ``checkpoint``/``resume_from``).
      trials: m >= 1, the identification window.
      repetitive: eliminate a torque common to the window's samples of the same time t_j
        (the repetitive disturbance; ``groups`` of :func:`jilc.identify`).
      friction, noise, acceleration_noise, seed: as :func:`jilc.identify`.
      rho: compute rho before and after (NaN if False); ``rho_kwargs`` go to
        :func:`jilc.contraction_factor`.

    Raises:
      ValueError: ``trials: ...`` when m < 1 or every run finished within m trials;
        ``samples: ...`` (from :func:`jilc.identify`) when the window is rank-deficient.
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"trials: must be an integer >= 1, got {trials!r}")
    check_noise(noise, acceleration_noise)
    for name, r in (("robot", robot), ("estimate", estimate)):
        if robot_batch_size(r) != 1 or np.ndim(r.masses) != 1:
            raise ValueError(f"{name}: identification takes one robot, not a batch")
    for key in ("checkpoint", "resume_from"):
        if key in run_kwargs:
            raise ValueError(f"{key}: run_with_identification sets it itself")
    m = int(trials)
    states, u = {}, {}

    def keep(state):
        k = int(state["next_k"])
        u[k] = np.moveaxis(state["u"], 1, 0)  # (B, N+1, n): u_k of the next trial
        if k == m:  # a copy: the loop fills its arrays in place
            states[m] = {key: np.array(v) for key, v in state.items()}

    without = run_ilc(robot, estimate, gains, algorithm, checkpoint=keep, **run_kwargs)
    if m not in states:
        raise ValueError(f"trials: every run finished within {m} trial(s) (at most "
                         f"{int(without.iterations.max()) + 1}); nothing is left to switch")
    B, N1, n = without.u.shape
    g = Gains(*[np.broadcast_to(np.asarray(x, np.float64), (B, n, n)) for x in without.gains])
    u[0] = np.zeros((B, N1, n))
    pairs = [(b, k) for k in range(m) for b in range(B)]
    j_star = np.array([_stop_samples(without, k)[b] for b, k in pairs])
    samples = trial_samples(robot, estimate, Gains(*[x[[b for b, _ in pairs]] for x in g]),
                            np.stack([u[k][b] for b, k in pairs]), dt_eff=without.dt, substeps=without.substeps,
                            placement=_one(without.placement), disturbance_scale=without.disturbance_scale[
                                [b for b, _ in pairs]],
                            reference=run_kwargs.get("reference"), disturbance=run_kwargs.get("disturbance"))
    data, j = window(samples, j_star)
    ident = identify(estimate, *data, friction=friction, noise=noise, acceleration_noise=acceleration_noise,
                     seed=seed, groups=j if repetitive else None)
    switched = run_ilc(robot, ident.estimate, gains, algorithm, resume_from=states[m], **run_kwargs)
    rk = rho_kwargs or {}
    before, after = ((contraction_factor(robot, estimate, **rk), contraction_factor(robot, ident.estimate, **rk))
                     if rho else (float("nan"), float("nan")))
    return SwitchResult(m, ident, without, switched, before, after)


def _one(placements) -> str:
    if len(set(placements)) != 1:
        raise ValueError(f"disturbance_placement: identification takes one placement for the batch, "
                         f"got {sorted(set(placements))}")
    return placements[0]
