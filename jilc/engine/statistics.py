"""What a trial measures per run: error maxima over the measured samples, the
excursions outside the safe regions, and whether the trial met the goal
(docs/model.md#4-one-trial, docs/model.md#6-goal-and-iteration-count)."""

from __future__ import annotations

import jax.numpy as jnp

from .carry import Carry, Excursion, TrialStats, Status
from .components.stop_rules import Observation, StopParams, argmax

__all__ = ["box_excess", "observe", "update_statistics", "update_excursion", "excursions", "no_excursion",
           "trial_stats", "reached_goal"]


def box_excess(s: StopParams, y) -> list:
    """Per joint, how far y_i is outside the CO box: max(y_i - Q_max,i, Q_min,i - y_i),
    >= 0 exactly where y_i <= Q_min,i or y_i >= Q_max,i."""
    return [jnp.maximum(y[i] - s.q_max[i], s.q_min[i] - y[i]) for i in range(len(y))]


def observe(s: StopParams, y, e, norm_e) -> Observation:
    """The :class:`Observation` of a sample from the measured output and its error."""
    return Observation(y=y, e=e, norm_e=norm_e, box_excess=box_excess(s, y))


def update_statistics(c: Carry, obs: Observation, measured) -> tuple:
    """Error maxima over the measured samples 0..j* (the violating sample is measured
    too, so a cut BEA trial reports ||e|| >= eps, as in the paper's Fig. 3).

    Returns (max_abs, norm_max, q_rec).
    """
    n = len(c.q)
    max_abs = tuple(jnp.where(measured, jnp.maximum(c.max_abs[i], jnp.abs(obs.e[i])), c.max_abs[i])
                    for i in range(n))
    norm_max = jnp.where(measured, jnp.maximum(c.norm_max, obs.norm_e), c.norm_max)
    q_rec = tuple(jnp.where(measured, obs.y[i], c.q_rec[i]) for i in range(n))
    return max_abs, norm_max, q_rec


def update_excursion(ex: Excursion, excess, joint, measured) -> Excursion:
    """The worst sample outside a safe region so far: ``excess`` >= 0 where outside
    (docs/model.md#4-one-trial), with the joint that is furthest out."""
    outside = measured & (excess >= 0.0)
    worse = outside & ((excess > ex.excess) | (ex.joint < 0))
    return Excursion(excess=jnp.where(worse, excess, ex.excess),
                     samples=ex.samples + outside.astype(jnp.int32),
                     joint=jnp.where(worse, joint, ex.joint))


def excursions(s: StopParams, c: Carry, obs: Observation, measured) -> tuple:
    """(cylinder, box): the trial's worst excursions outside the eps-hypercylinder
    (||e|| - eps) and outside the CO box (max_i of y_i - Q_max,i and Q_min,i - y_i),
    updated with sample j; tracked for every run whatever its stop rule."""
    cyl_joint, _ = argmax([jnp.abs(ei) for ei in obs.e])
    box_joint, box = argmax(obs.box_excess)
    return (update_excursion(c.cylinder, obs.norm_e - s.eps, cyl_joint, measured),
            update_excursion(c.box, box, box_joint, measured))


def no_excursion(dtype, B: int) -> Excursion:
    """Never outside yet: excess 0, no samples, joint -1."""
    return Excursion(jnp.zeros((B,), dtype), jnp.zeros((B,), jnp.int32), jnp.full((B,), -1, jnp.int32))


def trial_stats(c: Carry) -> TrialStats:
    """What a trial reports, from its final carry."""
    return TrialStats(j_star=c.j_star, stop_joint=c.stop_joint, max_abs_error=jnp.stack(c.max_abs),
                      error_norm_max=c.norm_max, diverged=c.status == Status.DIVERGED,
                      cylinder=c.cylinder, box=c.box,
                      saturated=jnp.zeros_like(c.j_star) if c.saturated is None else c.saturated)


def reached_goal(st, p, stats: TrialStats, active):
    """(B,) the trial met the goal: not cut, not diverged, max_j |e_i(t_j)| < mu for
    every joint (docs/model.md#6-goal-and-iteration-count)."""
    goal = active & (stats.j_star == st.N + 1) & ~stats.diverged
    for i in range(st.n):
        goal = goal & (stats.max_abs_error[i] < p.mu)
    return goal
