"""The parsimony ladder: each family calibrated, re-ranked at the paper's step, checked
on what the fit did not use.

Per family (:mod:`jilc.calibrate.families`), :func:`climb_family`:

1. screens at ``settings.dt`` (every variant of a discrete family; else the two-stage
   search of :func:`jilc.calibrate.run.calibrate`);
2. re-runs the ``rerank`` best of the screen at ``settings.fine_dt`` (the paper's
   1e-5) and ranks them there: the family's best is the best at the fine step;
3. runs the best's six runs with the disturbance off at both steps (claim 7, held out)
   and compares its final set-1 errors with the paper's (held out).

:func:`choose_default` picks the simplest family whose best meets the goal at the fine
step (every count within 2 of the paper's, all seven claims), else the best of all.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, NamedTuple

import numpy as np

from .families import Family
from .run import Evaluation, Settings, calibrate, evaluate, rank
from .score import GOAL_TOLERANCE, PAPER_SET1_FINAL, Scores, disturbance_claim, within_goal
from .space import Variants, discrete

__all__ = ["Climb", "climb_family", "with_fine_off", "choose_default", "meets_goal", "log_error_ratio"]


class Climb(NamedTuple):
    """One family's rung of the ladder."""

    family: Family
    screen: Evaluation  # every screened variant at settings.dt
    order: np.ndarray  # screen indices, best first at settings.dt
    fine_index: np.ndarray  # (R,) screen indices re-run at fine_dt, best first at fine_dt
    fine: Scores  # (R,) their scores at fine_dt, in the order of fine_index
    coarse_off: Scores  # (1,) the best's scores at settings.dt with the disturbance off in claim 7
    fine_off: Scores  # (1,) the same at fine_dt
    final_error: np.ndarray  # (2, n) the best's final max |e_i| of set 1 (BEA, CO) at fine_dt
    seconds: dict  # wall time of the screen, the re-rank and the checks


def _with_off(space, settings, v: Variants, s: Scores, dt: float) -> Scores:
    """(``s`` with claim 7 evaluated, the scores with the disturbance off): ``s`` are
    the variants' scores with the disturbance; the same runs are made without it."""
    _, _, off, _, _ = evaluate(space, settings, v._replace(scale=np.zeros_like(v.scale)), dt=dt)
    claim7 = disturbance_claim(s.iterations, off.iterations)  # both charged max_iterations if not converged
    return s._replace(claims=np.concatenate([s.claims[:, :-1], claim7[:, None]], axis=1)), off


def _take(s: Scores, idx) -> Scores:
    return Scores(*[np.asarray(x)[idx] for x in s])


def climb_family(fam: Family, settings: Settings, rerank: int, *, progress: Callable | None = None,
                 off_at_fine: bool | None = None) -> tuple:
    """One family's screen, re-rank at the fine step and held-out checks.

    Args:
      fam: the family.
      settings: the search's settings (``dt`` the screen's step, ``fine_dt`` the re-rank's).
      rerank: how many of the screen's best are re-run at ``fine_dt``.
      progress: called as progress(stage, done, total) during the screen.
      off_at_fine: run the best's six runs without the disturbance at ``fine_dt`` (claim 7
        there); None: only where the best meets the rest of the goal at ``fine_dt``
        (without it claim 7 cannot change whether the goal is met).

    Returns:
      (Climb, the best's scores with the disturbance off at (dt, fine_dt); the latter
      None where not run, and claim 7 at fine_dt then reads False).
    """
    space = fam.space
    t0 = time.perf_counter()
    if fam.discrete:
        v = discrete(space)
        rho, reached, s, _, factors = evaluate(space, settings, v)
        screen = Evaluation(v, rho, reached, s, np.ones(len(rho), int), factors)
    else:
        screen = calibrate(space, settings, progress=progress)
    t1 = time.perf_counter()
    order = rank(screen)
    top = order[: min(rerank, int(screen.reached.sum()))]
    fine_settings = dataclasses.replace(settings, batch_variants=max(len(top), 1))
    _, _, fine, results, _ = evaluate(space, fine_settings, screen.variants.take(top), dt=settings.fine_dt)
    at_fine = np.lexsort((fine.distance, fine.score))
    fine_index, fine = top[at_fine], _take(fine, at_fine)
    final = np.concatenate([r.final_max_abs_error for r in results])[: 6 * len(top)].reshape(len(top), 6, -1)
    best = int(fine_index[0])
    t2 = time.perf_counter()
    one, fine_best = screen.variants.take([best]), _take(fine, [0])
    coarse_off, off_coarse = _with_off(space, settings, one, _take(screen.scores, [best]), settings.dt)
    fine_off, off_fine = _take(fine, [0]), None
    if off_at_fine or (off_at_fine is None and within_goal(fine_best)[0]):
        fine_off, off_fine = _with_off(space, fine_settings, one, fine_best, settings.fine_dt)
    t3 = time.perf_counter()
    climb = Climb(fam, screen, order, fine_index, fine, coarse_off, fine_off, final[at_fine[0], 0:2],
                  dict(screen=t1 - t0, rerank=t2 - t1, held_out=t3 - t2))
    return climb, (off_coarse, off_fine)


def with_fine_off(c: Climb, settings: Settings) -> tuple:
    """(``c`` with claim 7 of its best evaluated at ``fine_dt``, the best's scores there
    with the disturbance off)."""
    t0 = time.perf_counter()
    one = c.screen.variants.take([int(c.fine_index[0])])
    fine_off, off = _with_off(c.family.space, dataclasses.replace(settings, batch_variants=1), one,
                              _take(c.fine, [0]), settings.fine_dt)
    seconds = dict(c.seconds, held_out=c.seconds["held_out"] + time.perf_counter() - t0)
    return c._replace(fine_off=fine_off, seconds=seconds), off


def meets_goal(s: Scores) -> np.ndarray:
    """(V,) bool: every count within 2 of the paper's and all seven claims held."""
    return within_goal(s, claims=s.claims.shape[1])


def choose_default(climbs) -> tuple:
    """(index into ``climbs``, reason): the simplest non-relaxed family whose best meets
    the goal at the fine step, else the non-relaxed family with the lowest fine score."""
    plain = [k for k, c in enumerate(climbs) if not c.family.relaxation]
    for k in sorted(plain, key=lambda k: climbs[k].family.free):
        if meets_goal(climbs[k].fine_off)[0]:
            return k, (f"{climbs[k].family.name} is the simplest family ({climbs[k].family.free} free unknowns) "
                       f"whose best meets the goal at dt = fine_dt (counts within {GOAL_TOLERANCE}, 7 claims)")
    k = min(plain, key=lambda k: (climbs[k].fine_off.score[0], climbs[k].fine_off.distance[0],
                                  -int(climbs[k].fine_off.claims[0].sum()), climbs[k].family.free))
    return k, (f"no family meets the goal at dt = fine_dt; {climbs[k].family.name} has the lowest score "
               f"there (distance + 5 x failed claims 1-6; ties: fewer free unknowns)")


def log_error_ratio(final_error: np.ndarray) -> np.ndarray:
    """(2, n) log10(jilc / paper) of the final set-1 errors (BEA, CO rows)."""
    return np.log10(np.asarray(final_error) / PAPER_SET1_FINAL)

