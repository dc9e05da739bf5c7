"""The step-wise API: the learning side of the composable trial, with the plant outside.

``run_ilc`` owns its plant. A real robot (or another simulator) runs its own trials;
the step-wise API learns from them one at a time, with the engine's own components
(no second transcription of a law or a rule):

* :func:`init` validates the configuration once (:func:`jilc.engine.batch.prepare`,
  a batch of one run whose plant is the estimate) and returns a :class:`Learner`
  holding u_0 = 0;
* :func:`monitor` is the per-sample check a real-time loop calls with y_j: the
  run's stop rule (``components/stop_rules.py``, BEA's hypercylinder or CO's box) and
  the divergence guard, compiled once per learner; :func:`monitor_function` is the
  same check as a pure JAX function, for a compiled controller or simulator;
* :func:`update` takes one measured :class:`~jilc.stepwise.trials.Trial` and
  returns the next learner holding u_{k+1}: the trial's statistics
  (``engine/statistics.py``) and the learning law (``components/laws.py``, (3.2) or
  PD; the Q filter) on the samples before the stop, with Ahat(y_j) from the closed
  loop's stage (``engine/closed_loop.py``). A trial that meets the goal keeps u_k
  (converged), as ``run_ilc`` does;
* :func:`export` writes u_k at a controller's rate (zero-order hold, NumPy or CSV).

A bad trial is a one-line ``ValueError`` and the learner is unchanged (it is
immutable: :func:`update` returns a new one). A u_{k+1} beyond the actuator limits
``u_max`` is reported (:attr:`Report.u_excess`, and a one-line warning).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import ALGORITHMS, Batch, prepare
from ..engine.carry import Excursion, Status
from ..engine.closed_loop import models, stage
from ..engine.components import laws, q_filter
from ..engine.components.stop_rules import STOP_RULES
from ..engine.signals import stage_signals
from ..engine.statistics import excursions, observe, reached_goal, update_statistics
from ..engine.thresholds import UNROLL_SUBSTEPS
from ..engine.trial import initial_carry, stop_check, trial_stats
from .derivatives import central_differences
from .trials import Trial, check_trial

__all__ = ["Learner", "Report", "Monitor", "init", "monitor", "monitor_function", "update", "export"]


class Report(NamedTuple):
    """What :func:`update` measured on a trial (as ``IlcResult`` reports it per trial).

    Attributes:
      k: the trial's index.
      j_star: the sample it stopped at (measured; learning on 0..j*-1), N + 1 if it ran to T.
      cut: the stop rule stopped it.
      diverged: non-finite rates or beyond the divergence guard (u_k kept).
      stop_joint: the joint that cut it, -1 if none.
      max_abs_error: (n,) max_j |e_i(t_j)| over the measured samples 0..j*.
      error_norm_max: max_j ||e(t_j)|| over them.
      excursion: {cylinder,box}_{excess [rad], samples, joint}: outside the eps-cylinder, the CO box.
      converged: the trial met the goal (u_k kept).
      u_excess: (n,) max_j |u_{k+1,i}| - u_max_i (> 0: beyond the limit); None without u_max.
    """

    k: int  # the trial's index
    j_star: int  # the sample it stopped at (measured; learning on 0..j*-1), N + 1 if it ran to T
    cut: bool  # the stop rule stopped it
    diverged: bool  # non-finite rates or beyond the divergence guard (u_k kept)
    stop_joint: int  # the joint that cut it, -1 if none
    max_abs_error: np.ndarray  # (n,) max_j |e_i(t_j)| over the measured samples 0..j*
    error_norm_max: float  # max_j ||e(t_j)|| over them
    excursion: dict  # {cylinder,box}_{excess [rad], samples, joint}: outside the eps-cylinder, the CO box
    converged: bool  # the trial met the goal (u_k kept)
    u_excess: np.ndarray | None  # (n,) max_j |u_{k+1,i}| - u_max_i (> 0: beyond the limit); None without u_max


@dataclasses.dataclass(frozen=True)
class Learner:
    """The step-wise learner: the validated one-run batch and u_k (immutable).

    Attributes:
      batch: the static part and per-run parameters (B = 1) of ``engine/batch.py``.
      u: (N + 1, n) u_k on the grid t_j = j dt_eff.
      k: the index of the next trial.
      converged: the last trial met the goal.
      diverged: the last trial diverged.
      u_max: (n,) actuator limits [N m], None: not checked.
      derivatives: (t, y) -> (y', y'') where a trial has no rates.
      last: the last trial's :class:`Report`.
      compiled: the monitor's executable (compiled in :func:`init`).
    """

    batch: Batch  # static part and per-run parameters (B = 1) of engine/batch.py
    u: np.ndarray  # (N + 1, n) u_k on the grid t_j = j dt_eff
    k: int = 0  # the index of the next trial
    converged: bool = False  # the last trial met the goal
    diverged: bool = False  # the last trial diverged
    u_max: np.ndarray | None = None  # (n,) actuator limits [N m], None: not checked
    derivatives: Callable = central_differences  # (t, y) -> (y', y'') where a trial has no rates
    last: Report | None = None  # the last trial's report
    compiled: Callable | None = dataclasses.field(default=None, compare=False, repr=False)  # monitor's executable

    @property
    def N(self) -> int:
        return self.batch.st.N

    @property
    def dt(self) -> float:
        """The grid's step T / N [s]."""
        return self.batch.st.dt_eff

    @property
    def t(self) -> np.ndarray:
        """(N + 1,) the grid's times."""
        return np.arange(self.N + 1) * self.dt


def init(estimate, gains, algorithm="bea", *, u0=None, u_max=None, derivatives: Callable | None = None,
         **options) -> Learner:
    """A learner for one run: the robot estimate (Ahat of (3.1), L of (3.2)), its gains,
    a stop rule and a learning law; u_0 = 0 (or ``u0``).

    Args:
      estimate: the controller's :class:`~jilc.Robot` (one robot, not a batch).
      gains: :class:`~jilc.Gains` of one run (Kp, Kv: the robot's feedback; Lp, Lv: (3.2)).
      algorithm: the stop rule, "bea", "co", "ilc" or a registered rule.
      u0: (N + 1, n) a first feed-forward; default zeros.
      u_max: (n,) actuator torque limits > 0; a u_{k+1} beyond them is reported.
      derivatives: ``(t, y) -> (y', y'')`` for trials without measured rates;
        default :func:`~jilc.stepwise.derivatives.central_differences`.
      **options: the batch options of :func:`jilc.run_ilc` that concern learning: dt,
        T, eps, mu, bounds, co_margin, reference, law, gamma_p, gamma_d, q_cutoff,
        q_order, divergence_guard (an unknown one is a TypeError).

    Returns:
      The :class:`Learner` holding u_0, before trial 0.

    Raises:
      ValueError: a bad option, ``u0`` or ``u_max`` (one line, as ``run_ilc``'s).
    """
    for key in ("disturbance", "disturbance_scale", "disturbance_placement", "substeps"):
        if key in options:
            raise TypeError(f"init() got an unexpected keyword argument {key!r} (the plant is outside)")
    with jax.enable_x64(True):
        batch = prepare(estimate, estimate, gains, algorithm, disturbance_scale=0.0, **options)
    if len(batch.algorithms) != 1:
        raise ValueError(f"gains: a learner is one run, got a batch of {len(batch.algorithms)}")
    st = batch.st
    shape = (st.N + 1, st.n)
    u = np.zeros(shape) if u0 is None else np.array(u0, dtype=np.float64)
    if u.shape != shape or not np.all(np.isfinite(u)):
        raise ValueError(f"u0: expected finite values of shape {shape}, got shape {u.shape}")
    if u_max is not None:
        u_max = np.asarray(u_max, dtype=np.float64)
        if u_max.shape != (st.n,) or not np.all(np.isfinite(u_max) & (u_max > 0)):
            raise ValueError(f"u_max: expected {st.n} finite limits > 0, got {u_max.tolist()!r}")
    batch = _builtin_rules(batch)
    mon = monitor_function(batch)
    with jax.enable_x64(True):  # compiled ahead: a real-time loop's call runs no tracing or cache lookup
        compiled = _check.lower(mon, np.int32(0), np.zeros(st.n)).compile()
    return Learner(batch=batch, u=u, u_max=u_max, derivatives=derivatives or central_differences,
                   compiled=functools.partial(compiled, mon))


def _builtin_rules(batch: Batch) -> Batch:
    """The batch with every built-in stop rule in its static part and the run's as its
    code, so that one compiled update and monitor serve BEA, CO and plain ILC."""
    rule = batch.st.stop_rules[int(batch.p.stop.rule[0])]
    rules = tuple(STOP_RULES.resolve(name) for name in ALGORITHMS)
    if rule not in rules:
        return batch
    code = jnp.asarray([rules.index(rule)], jnp.int32)
    return dataclasses.replace(batch, st=dataclasses.replace(batch.st, stop_rules=rules),
                               p=batch.p._replace(stop=batch.p.stop._replace(rule=code)))


def _observe(st, p, j, y, yd, ydd, alive):
    """The engine's observation of sample ``j`` (y, y', y'': n arrays (1,)) and the run's
    stop rule and divergence guard on it: (signals, ||e||, obs, cut, diverged, joint)."""
    sig = stage_signals(st, j.astype(st.dtype) * st.dt_eff, min(st.substeps, UNROLL_SUBSTEPS))  # as trial.sample
    norm_e = jnp.sqrt(sum((sig[0][0][i] - y[i]) ** 2 for i in range(st.n)))
    obs = observe(p.stop, y, [sig[0][0][i] - y[i] for i in range(st.n)], norm_e)
    cut, diverged, joint = stop_check(st, p, obs, y, yd, ydd, alive)
    return sig, norm_e, obs, cut, diverged, joint


class _StopPart(NamedTuple):
    stop: object  # StopParams
    guard: jax.Array


@jax.tree_util.register_pytree_node_class
class Monitor:
    """The monitor as a pure JAX function ``monitor(j, y_j (n,)) -> stop`` (a bool
    scalar): the run's stop rule or the divergence guard (|y_i| above it, or non-finite)
    flags sample j. A pytree (the stop rules' parameters are its leaves, the static
    part its structure), so one compiled controller or simulator serves every run of
    the same configuration."""

    def __init__(self, st, part: _StopPart):
        self.st, self.part = st, part

    def tree_flatten(self):
        return (self.part,), self.st

    @classmethod
    def tree_unflatten(cls, st, children):
        return cls(st, *children)

    def __call__(self, j, y):
        st = self.st
        y = jnp.asarray(y, st.dtype)
        yj = [y[i][None] for i in range(st.n)]
        zeros = [jnp.zeros((1,), st.dtype)] * st.n
        cut, diverged = _observe(st, self.part, jnp.asarray(j, jnp.int32), yj, zeros, zeros, jnp.ones((1,), bool))[3:5]
        return (cut | diverged)[0]


def monitor_function(learner_or_batch) -> Monitor:
    """The learner's :class:`Monitor`: its per-sample check as a pure JAX function.

    Args:
      learner_or_batch: a :class:`Learner` (or its ``batch``).

    Returns:
      The :class:`Monitor`, ``(j, y_j (n,)) -> stop`` (a bool scalar).
    """
    batch = learner_or_batch.batch if isinstance(learner_or_batch, Learner) else learner_or_batch
    return Monitor(batch.st, _StopPart(batch.p.stop, batch.p.guard))


_check = jax.jit(lambda mon, j, y: mon(j, y))


def monitor(learner: Learner, j: int, y_j) -> bool:
    """Whether the trial stops at sample ``j`` with the measured output ``y_j`` (n,): the
    run's stop rule (BEA, CO; never for plain ILC) or the divergence guard. Compiled
    once per configuration; a real-time loop calls it every sample and stops the
    trial at the first True (that sample is measured: it is the trial's ``stop``).

    Args:
      learner: the :class:`Learner`.
      j: the sample's index on the grid, 0..N.
      y_j: (n,) the measured positions at t_j [rad].

    Returns:
      Whether the trial stops at sample j.
    """
    with jax.enable_x64(True):
        if learner.compiled is None:
            return bool(_check(monitor_function(learner), j, np.asarray(y_j, dtype=np.float64)))
        return bool(learner.compiled(np.int32(j), np.asarray(y_j, dtype=np.float64)))


@functools.partial(jax.jit, static_argnums=0)
def _learn(st, p, y, yd, ydd, u, m, learn_end):
    """trial.sample's steps on the measured samples 0..m-1 of (y, y', y'') (N+1, n), the
    plant's integration replaced by the next measured sample: the observation, the stop
    rule and guard, the statistics, and the law on the samples j < j* (and j <
    ``learn_end``) with Ahat(y_j) from the closed loop's stage and the measured y''_j;
    then the Q filter. Returns (TrialStats, u_{k+1} (N+1, n))."""
    mods = models(st, p)
    ahead = 0.5 * (st.dt_eff / st.substeps)

    def body(c, xs):
        j, yj, ydj, yddj, uj = xs
        col = lambda a: [a[i][None] for i in range(st.n)]  # noqa: E731
        y_j, yd_j, u_j = col(yj), col(ydj), col(uj)
        alive = c.alive & (j < m)
        sig, norm_e, obs, cut, diverged, joint = _observe(st, p, j, y_j, yd_j, col(yddj), alive)
        x = stage(st, p, mods, u_j, sig[0], y_j, yd_j, keep_Ahat=laws.needs_Ahat(st.laws), extra=norm_e,
                  ahead=ahead)
        x = x._replace(ydd=col(yddj))  # the measured y''_j (the stage's own is the estimate's)
        sampled = alive & ~diverged
        max_abs, norm_max, q_rec = update_statistics(c, obs, sampled)
        cylinder, box = excursions(p.stop, c, obs, sampled)
        stopped = cut | diverged
        status = jnp.where(cut, Status.CUT, jnp.where(diverged, Status.DIVERGED, c.status)).astype(jnp.int32)
        c = c._replace(max_abs=max_abs, norm_max=norm_max, q_rec=q_rec, status=status,
                       j_star=jnp.where(stopped, j, c.j_star).astype(jnp.int32),
                       stop_joint=jnp.where(cut, joint, c.stop_joint).astype(jnp.int32), cylinder=cylinder, box=box)
        u_next = laws.update(st.laws, p.law, u_j, x, alive & ~stopped & (j < learn_end))
        return c, jnp.concatenate(u_next)

    js = jnp.arange(st.N + 1, dtype=jnp.int32)
    c, u_next = jax.lax.scan(body, initial_carry(st, jnp.ones((1,), bool)), (js, y, yd, ydd, u))
    if st.q_order:
        u_next = jnp.stack(q_filter.apply(st.q_order, p.law.q, [u_next[:, i:i + 1] for i in range(st.n)], st.N),
                           axis=1)[:, :, 0]
    return trial_stats(c), u_next


def _pad(a: np.ndarray, rows: int) -> np.ndarray:
    """``a`` (m, n) to (rows, n), repeating its last sample (never read: the samples past
    the stop are masked)."""
    return np.concatenate([a, np.repeat(a[-1:], rows - a.shape[0], axis=0)]) if a.shape[0] < rows else a


def update(learner: Learner, trial: Trial) -> Learner:
    """The learner after one measured trial: u_{k+1} and the trial's :class:`Report`.

    The trial's samples past its stop are not read (j* = the stop, or the first sample
    the rule or the guard flags, whichever comes first). A trial that meets the goal or
    diverges keeps u_k. Raises a one-line ValueError for a bad trial (the learner is
    unchanged); warns (one line) when u_{k+1} exceeds ``u_max``.

    Args:
      learner: the :class:`Learner` holding u_k.
      trial: trial k, measured under u_k (:class:`~jilc.stepwise.trials.Trial`).

    Returns:
      The :class:`Learner` holding u_{k+1}, with the trial's :class:`Report` as ``last``.

    Raises:
      ValueError: a bad trial (non-finite, wrong length, time stamps, stop index) or
        non-finite estimated rates; the learner is unchanged.
    """
    st = learner.batch.st
    tr = check_trial(trial, st.N, st.n, st.dt_eff)
    m = tr.t.shape[0] if tr.stop is None else tr.stop + 1
    t, y = tr.t[:m], tr.q[:m]
    if tr.qd is None or tr.qdd is None:
        if m < 3:
            raise ValueError(f"trial.q: {m} samples; estimating y' and y'' needs at least 3 (or give qd and qdd)")
        yd_est, ydd_est = learner.derivatives(t, y)
    yd = tr.qd[:m] if tr.qd is not None else np.asarray(yd_est, dtype=np.float64)
    ydd = tr.qdd[:m] if tr.qdd is not None else np.asarray(ydd_est, dtype=np.float64)
    for name, a in (("qd", yd), ("qdd", ydd)):
        if a.shape != y.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"derivatives: the estimated {name} must be finite of shape {y.shape}, got shape "
                             f"{a.shape}" + ("" if a.shape != y.shape else " with non-finite values"))
    y, yd, ydd = (_pad(a, st.N + 1) for a in (y, yd, ydd))
    with jax.enable_x64(True):
        p = learner.batch.p
        learn_end = st.N + 1 if tr.stop is None else tr.stop
        stats, u_learned = _learn(st, p, y, yd, ydd, learner.u, m, learn_end)
        stopped_at = min(int(stats.j_star[0]), learn_end)
        goal = bool(reached_goal(st, p, stats._replace(j_star=jnp.asarray([stopped_at])), jnp.ones((1,), bool))[0])
        diverged = bool(stats.diverged[0])
        if goal or diverged:
            u_next = learner.u
        else:
            u_next = np.asarray(u_learned)
    u_excess = None
    if learner.u_max is not None:
        u_excess = np.max(np.abs(u_next), axis=0) - learner.u_max
        if np.any(u_excess > 0):
            i = int(np.argmax(u_excess))
            warnings.warn(f"u_max: u_{learner.k + 1} exceeds joint {i}'s limit {learner.u_max[i]:g} by "
                          f"{u_excess[i]:.4g}", stacklevel=2)
    ex = {}
    for region, e in (("cylinder", stats.cylinder), ("box", stats.box)):
        e = Excursion(*(np.asarray(x)[0] for x in e))
        ex.update({f"{region}_excess": float(e.excess), f"{region}_samples": int(e.samples),
                   f"{region}_joint": int(e.joint)})
    report = Report(k=learner.k, j_star=stopped_at if stopped_at <= st.N else st.N + 1,
                    cut=bool(int(stats.j_star[0]) == stopped_at and int(stats.stop_joint[0]) >= 0),
                    diverged=diverged, stop_joint=int(stats.stop_joint[0]),
                    max_abs_error=np.asarray(stats.max_abs_error)[:, 0], error_norm_max=float(stats.error_norm_max[0]),
                    excursion=ex, converged=goal, u_excess=u_excess)
    return dataclasses.replace(learner, u=u_next, k=learner.k + 1, converged=goal, diverged=diverged, last=report)


def export(learner: Learner, rate: float, path=None) -> tuple:
    """u_k at a controller's ``rate`` [Hz] over [0, T] as the engine applies it (zero-order
    hold of the sample t_j over [t_j, t_{j+1})): (t (M,), u (M, n)); with ``path`` also
    a CSV (header ``t,u0,..``) written atomically.

    Args:
      learner: the :class:`Learner` holding u_k.
      rate: the controller's rate [Hz], > 0.
      path: where to write the CSV; None: no file.

    Returns:
      (t (M,), u (M, n)): the controller's times [s] and u_k at them [N m].
    """
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: must be finite and > 0 [Hz], got {rate!r}")
    T = learner.N * learner.dt
    t = np.arange(int(np.floor(T * rate + 1e-9)) + 1) / rate
    j = np.minimum(np.floor(t / learner.dt + 1e-9).astype(np.int64), learner.N)
    u = learner.u[j]
    if path is not None:
        from ..results.atomic import atomic_write_text

        header = ",".join(["t"] + [f"u{i}" for i in range(u.shape[1])])
        rows = "\n".join(",".join(repr(float(v)) for v in (ti, *ui)) for ti, ui in zip(t, u))
        atomic_write_text(Path(path), header + "\n" + rows + "\n")
    return t, u
