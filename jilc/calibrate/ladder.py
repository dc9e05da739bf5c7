"""The parsimony ladder: each family calibrated, re-ranked at the paper's step, checked
on what the fit did not use.

Per family (:mod:`jilc.calibrate.families`), :func:`climb_family`:

1. screens at ``settings.dt`` (every variant of a discrete family; else the two-stage
   search of :func:`jilc.calibrate.run.calibrate`);
2. re-runs the best of the screen at ``settings.fine_dt`` (the paper's 1e-5) and
   ranks them there: the family's best is the best at the fine step. :func:`rerank`
   pools the re-runs of every family into one sequence of engine calls; a recorded
   screen (:func:`screen_from_record`) can be re-ranked without screening again;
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
from .score import GOAL_TOLERANCE, PAPER_SET1_FINAL, SCORED, Scores, disturbance_claim, within_goal
from .space import Space, Variants, discrete

__all__ = ["Climb", "climb_family", "screen_family", "screen_from_record", "final_variants", "rerank", "FINAL",
           "with_fine_off", "with_fine_off_all", "choose_default", "meets_goal", "log_error_ratio"]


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


def final_variants(e: Evaluation) -> Variants:
    """The variants of ``e`` with their estimate's final factors (after the scaling to
    rho) as the errors: run with a space whose ``target_rho`` is None they give the
    same models (so variants of different families run in one engine call)."""
    f = np.asarray(e.factors)
    return e.variants._replace(mass_error=f[:, 0], com_error=f[:, 1], inertia_error=f[:, 2])


FINAL = Space(target_rho=None)  # models() of final_variants: the factors as given


def screen_family(fam: Family, settings: Settings, *, progress: Callable | None = None) -> Evaluation:
    """One family's screen at ``settings.dt``: every variant of a discrete family, else
    the two-stage search of :func:`jilc.calibrate.run.calibrate`."""
    if fam.discrete:
        v = discrete(fam.space)
        rho, reached, s, _, factors = evaluate(fam.space, settings, v)
        return Evaluation(v, rho, reached, s, np.ones(len(rho), int), factors)
    return calibrate(fam.space, settings, progress=progress)


def screen_from_record(rows: dict, max_iterations: int, penalty: float = 5.0) -> Evaluation:
    """A family's screen as recorded (``calibration_screen.json``: the unknowns as the
    model uses them, best first, with the counts, claims 1-6 and distance at the
    screen's step). Its variants are final (run them with :data:`FINAL`); what the
    record does not keep (cut trials, the main joint) reads -1, and rho NaN."""
    from ..engine.batch import PLACEMENTS

    V = len(rows["radius"])
    col = lambda name: np.stack([np.asarray(rows[f"{name}_{j}"], float) for j in (1, 2, 3)], axis=1)
    f = np.stack([col("mass"), col("com"), col("inertia")], axis=1)
    v = Variants(radius=np.asarray(rows["radius"], float), mass_error=f[:, 0], com_error=f[:, 1],
                 inertia_error=f[:, 2], co_margin=np.asarray(rows["co_margin"], float),
                 placement=np.asarray([PLACEMENTS.index(p) for p in rows["placement"]]),
                 scale=np.asarray(rows["scale"], float))
    its = np.asarray(rows["iterations"], int)
    claims = np.concatenate([np.asarray(rows["claims"], bool), np.zeros((V, 1), bool)], axis=1)
    distance = np.asarray(rows["distance"], int)
    s = Scores(its, its < max_iterations, np.full(its.shape, -1), np.full((V, 3), -1), claims, distance,
               distance + penalty * (SCORED - claims[:, :SCORED].sum(axis=1)))
    return Evaluation(v, np.full(V, np.nan), np.asarray(rows["reached"], bool), s, np.ones(V, int), f)


def rerank(fams, screens, settings: Settings, counts, *, on_batch: Callable | None = None, done=None,
           done_seconds: float = 0.0) -> list:
    """Re-run the ``counts[i]`` best of each screen ``screens[i]`` at ``settings.fine_dt``
    (and at ``settings.dt``, with this code) pooled in one sequence of engine calls of
    ``settings.fine_batch_variants`` variants (0: all in one), rank each family's at the
    fine step, and run the held-out checks of each family's best at ``settings.dt``.

    Args:
      fams: the families.
      screens: their screens (:class:`Evaluation`), in the order of ``fams``.
      settings: the search's settings.
      counts: per family, how many of its screen's best are re-run.
      on_batch: called as on_batch(done, total, seconds, parts) after each fine engine
        call; ``parts`` the (Scores, (v, 6, n) final max |e|) of each call so far.
      done: such ``parts`` of an interrupted re-rank of the same variants (not run again).
      done_seconds: the fine seconds those took (counted in the re-rank's time).

    Returns:
      list of (Climb, the best's scores with the disturbance off at settings.dt); the
      fine held-out check is :func:`with_fine_off`'s.
    """
    t0 = time.perf_counter()
    orders = [rank(e) for e in screens]
    tops = [o[: min(int(c), int(e.reached.sum()))] for o, e, c in zip(orders, screens, counts)]
    pooled = Variants.concat([final_variants(e).take(t) for e, t in zip(screens, tops)])
    owner = np.concatenate([np.full(len(t), k) for k, t in enumerate(tops)])
    coarse_settings = dataclasses.replace(settings, batch_variants=max(len(owner), 1))
    _, _, coarse, _, _ = evaluate(FINAL, coarse_settings, pooled)
    t1 = time.perf_counter()
    # the fine calls: each family's best first (so a cut-short run has every family's best)
    within = np.concatenate([np.arange(len(t)) for t in tops])
    go = np.lexsort((owner, within))
    size = settings.fine_batch_variants or max(len(go), 1)
    fine_settings = dataclasses.replace(settings, batch_variants=size)
    parts = [] if done is None else list(done)  # (Scores, final errors) of each finished call
    for start in range(sum(len(p[0].score) for p in parts), len(go), size):
        _, _, sc, results, _ = evaluate(FINAL, fine_settings, pooled.take(go[start:start + size]),
                                        dt=settings.fine_dt)
        parts.append((sc, np.concatenate([r.final_max_abs_error for r in results]).reshape(len(sc.score), 6, -1)))
        if on_batch is not None:
            on_batch(min(start + size, len(go)), len(go), time.perf_counter() - t1 + done_seconds, parts)
    fine_go = Scores(*[np.concatenate(x)[: len(go)] for x in zip(*[p[0] for p in parts])])
    final_go = np.concatenate([p[1] for p in parts])[: len(go)]
    back = np.argsort(go)
    fine, final = _take(fine_go, back), final_go[back]
    t2 = time.perf_counter()
    climbs, start = [], 0
    bests = []
    for k, (fam, e, o, t) in enumerate(zip(fams, screens, orders, tops)):
        mine = np.arange(start, start + len(t))
        start += len(t)
        e = e._replace(scores=Scores(*[_put(x, t, y[mine]) for x, y in zip(e.scores, coarse)]))
        f = _take(fine, mine)
        at_fine = np.lexsort((f.distance, f.score))
        climbs.append(Climb(fam, e, o, t[at_fine], _take(f, at_fine), None, _take(f, at_fine[:1]),
                            final[mine[at_fine[0]], 0:2], {}))
        bests.append(int(t[at_fine[0]]))
    share = (t2 - t0 + done_seconds) / max(len(owner), 1)
    # held out at settings.dt: the bests' six runs with the disturbance off, pooled
    one = Variants.concat([final_variants(c.screen).take([b]) for c, b in zip(climbs, bests)])
    on = Scores(*[np.concatenate(x) for x in zip(*[_take(c.screen.scores, [b]) for c, b in zip(climbs, bests)])])
    off_settings = dataclasses.replace(settings, batch_variants=len(bests))
    on, off = _with_off(FINAL, off_settings, one, on, settings.dt)
    t3 = time.perf_counter()
    out = []
    for k, (c, t) in enumerate(zip(climbs, tops)):
        seconds = dict(rerank=share * len(t), held_out=(t3 - t2) / len(climbs))
        out.append((c._replace(coarse_off=_take(on, [k]), seconds=seconds), _take(off, [k])))
    return out


def _put(x, idx, values):
    x = np.array(x, copy=True)
    x[idx] = values
    return x


def climb_family(fam: Family, settings: Settings, rerank_count: int, *, progress: Callable | None = None,
                 off_at_fine: bool | None = None) -> tuple:
    """One family's screen, re-rank at the fine step and held-out checks.

    Args:
      fam: the family.
      settings: the search's settings (``dt`` the screen's step, ``fine_dt`` the re-rank's).
      rerank_count: how many of the screen's best are re-run at ``fine_dt``.
      progress: called as progress(stage, done, total) during the screen.
      off_at_fine: run the best's six runs without the disturbance at ``fine_dt`` (claim 7
        there); None: only where the best meets the rest of the goal at ``fine_dt``
        (without it claim 7 cannot change whether the goal is met).

    Returns:
      (Climb, the best's scores with the disturbance off at (dt, fine_dt); the latter
      None where not run, and claim 7 at fine_dt then reads False).
    """
    t0 = time.perf_counter()
    screen = screen_family(fam, settings, progress=progress)
    t1 = time.perf_counter()
    (c, off_coarse), = rerank([fam], [screen], settings, [rerank_count])
    c = c._replace(seconds=dict(c.seconds, screen=t1 - t0))
    off_fine = None
    if off_at_fine or (off_at_fine is None and within_goal(c.fine)[:1].all()):
        c, off_fine = with_fine_off(c, settings)
    return c, (off_coarse, off_fine)


def with_fine_off(c: Climb, settings: Settings) -> tuple:
    """(``c`` with claim 7 of its best evaluated at ``fine_dt``, the best's scores there
    with the disturbance off)."""
    t0 = time.perf_counter()
    one = final_variants(c.screen).take([int(c.fine_index[0])])
    fine_off, off = _with_off(FINAL, dataclasses.replace(settings, batch_variants=1), one,
                              _take(c.fine, [0]), settings.fine_dt)
    seconds = dict(c.seconds, held_out=c.seconds.get("held_out", 0.0) + time.perf_counter() - t0)
    return c._replace(fine_off=fine_off, seconds=seconds), off


def with_fine_off_all(climbs, settings: Settings) -> tuple:
    """(``climbs`` with claim 7 of every family's best evaluated at ``fine_dt``, the bests'
    scores there with the disturbance off): the bests' runs pooled in one engine call."""
    t0 = time.perf_counter()
    one = Variants.concat([final_variants(c.screen).take([int(c.fine_index[0])]) for c in climbs])
    on = Scores(*[np.concatenate(x) for x in zip(*[_take(c.fine, [0]) for c in climbs])])
    fine_off, off = _with_off(FINAL, dataclasses.replace(settings, batch_variants=len(climbs)), one, on,
                              settings.fine_dt)
    share = (time.perf_counter() - t0) / max(len(climbs), 1)
    out = [c._replace(fine_off=_take(fine_off, [k]),
                      seconds=dict(c.seconds, held_out=c.seconds.get("held_out", 0.0) + share))
           for k, c in enumerate(climbs)]
    return out, [_take(off, [k]) for k in range(len(climbs))]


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

