"""The jitted ILC iteration: trial k and the update (3.2) of a whole batch in one call.

With a Q filter in the batch, the update is u_{k+1} = Q(u_k + step) on the whole
grid after the trial (:mod:`jilc.engine.components.q_filter`). With a trial-level
law (gradient, norm-optimal) in the batch, its step is added after the trial, from
the trial linearised along u_k (:mod:`jilc.engine.linearised`), before the Q filter;
with an encoder it learns from the measured error. The norm-optimal runs' conjugate
gradients' relative residual is the trial's ``cg_residual``.

Every executor (:mod:`jilc.engine.executors`) calls :func:`batched_iteration` (one
trial per call, on one device or sharded over a mesh) or
:func:`jilc.engine.pipeline.pipelined_iterations` (P trials per call). Finished runs
are masked (their u and statistics stay frozen), and nothing recompiles between
iterations or when gains, eps, bounds or the disturbance scale change.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .batch import Params, Static
from .components import laws, q_filter, randomness
from .linearised import linearise
from .measured import update as measured_update
from .parallel import runs_last
from .pipeline import pipelined_iterations
from .trial import initial_carry, make_trial, models, reached_goal, trial_stats

__all__ = ["batched_iteration", "compile_count"]


def _one_iteration(st: Static, p: Params, u, active, last, record, learn, q_base, trial=None):
    """:func:`batched_iteration` of the runs at hand (all of them, or one device's)."""
    draws = randomness.draw(st, p, trial, in_scan=True) if st.draws else None
    p = randomness.with_amplitude(p, draws)  # this trial's amplitude of eta
    y = None
    if learn and st.sensor.offline:  # the update from the trial's measured samples
        _, stats, y = make_trial(st)(p, u, active, True, False, None, draws)
        u_next = measured_update(st, p, models(st, p), u, y, stats.j_star, active)
        q_traj = (tuple(jnp.where(active, yi, qi) for yi, qi in zip(y, q_base)) if q_base is not None else y) \
            if record else None
    else:
        u_next, stats, q_traj = make_trial(st)(p, u, active, record, learn, q_base, draws)
    if learn and laws.trial_level(st.laws):  # u_k + beta J^T e, or the norm-optimal du (docs/laws.md)
        u_next, residual = laws.trial_update(st.laws, p.law, u_next, linearise(st, p, u, stats.j_star, y),
                                             info=True)
        if laws.reports_residual(st.laws):  # the norm-optimal runs' CG relative residual, per trial
            stats = stats._replace(cg_residual=residual)
    if learn and st.q_order:  # u_{k+1} = Q(u_k + step) on the whole grid (docs/laws.md)
        u_next = q_filter.apply(st.q_order, p.law.q, u_next, st.N)
    goal = reached_goal(st, p, stats, active)
    keep = goal | stats.diverged | ~active | last  # the feed-forward of the last trial
    u_out = tuple(jnp.where(keep, u[i], u_next[i]) for i in range(st.n))
    return u_out, stats, goal, q_traj


def _runs_last(tree):
    """:func:`jilc.engine.parallel.runs_last` of every array of ``tree``."""
    return jax.tree_util.tree_map(lambda x: runs_last(jnp.ndim(x)), tree)


@functools.partial(jax.jit, static_argnames=("st", "record", "learn", "mesh"), donate_argnames=("u", "q_base"))
def batched_iteration(st: Static, p: Params, u, active, last, record=False, learn=True, q_base=None, mesh=None,
                      trial=None):
    """Trial k and update for the whole batch; runs that finish keep their u_k.

    Args:
      st: the batch's :class:`~jilc.engine.batch.Static` (fixes the program).
      p: its :class:`~jilc.engine.batch.Params`, batch axis last.
      u: n arrays (samples, B), u_k (donated).
      active: (B,) bool, the runs that still iterate.
      last: True at the last allowed trial (every run keeps its u_k).
      record: the active runs' positions are written into ``q_base``.
      learn: False only measures the trial (the returned u is u_k).
      q_base: n arrays (samples, B) (donated; default zeros) whose inactive columns
        come back as they were.
      mesh: the batch sharded over its axis "b"
        (:class:`jilc.engine.parallel.DeviceLayout`): every device runs the trial of
        its own runs, its own loop ending when none of them is alive, with no
        communication between the devices (the runs are independent).
      trial: (B,) int32, each run's trial index k (the draws of a batch with
        randomness, :mod:`jilc.engine.components.randomness`); None without any.

    Returns:
      (u_{k+1}, TrialStats, goal (B,), recorded positions or None).
    """
    one = functools.partial(_one_iteration, st, record=record, learn=learn)
    if st.draws and trial is None:
        raise ValueError("trial: a batch with random draws needs each run's trial index")
    if mesh is None:
        return one(p, u, active, last, q_base=q_base, trial=trial)
    args = (p, u, active, last, q_base, trial)
    # the outputs' shapes without tracing the trial twice: u_{k+1} and the positions
    # are shaped as u, the goal as ``active``, the statistics as those of sample 0
    stats = jax.eval_shape(lambda a: trial_stats(initial_carry(st, a)), active)
    if learn and laws.reports_residual(st.laws):
        stats = stats._replace(cg_residual=jax.ShapeDtypeStruct(active.shape, st.dtype))
    out = (u, stats, active, u if record else None)
    return jax.shard_map(lambda *a: one(*a[:4], q_base=a[4], trial=a[5]), mesh=mesh, in_specs=_runs_last(args),
                         out_specs=_runs_last(out), check_vma=False)(*args)


def compile_count() -> int:
    """How many programs of the batched iteration JAX has compiled in this process."""
    return batched_iteration._cache_size() + pipelined_iterations._cache_size()
