"""Evaluating model variants: each variant's six paper runs as members of one engine batch.

:func:`evaluate` runs V variants x (gain sets 1-3 x BEA, CO) in batches of
``batch_variants`` variants (one compiled call each: the robot's and the estimate's
parameters, the CO box and the disturbance are per-run array leaves) and scores
them (:mod:`jilc.calibrate.score`). :func:`calibrate` is the two-stage search.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import numpy as np

from ..engine.batch import PLACEMENTS
from ..engine.gains import paper_gains, stack_gains
from ..engine.loop import run_ilc
from ..model.robot import FIELD_NDIM, Robot
from .score import PAPER_RUNS, Scores, score
from .space import Space, Variants, draw, models, perturb

__all__ = ["Settings", "Evaluation", "evaluate", "calibrate", "RUNS_PER_VARIANT"]

RUNS_PER_VARIANT = len(PAPER_RUNS)


@dataclasses.dataclass(frozen=True)
class Settings:
    """How the search runs (config keys under ``calibration``)."""

    samples: int = 2000  # variants of the first, broad stage
    refine_best: int = 16  # variants around which the second stage samples
    refine_per: int = 24  # variants drawn around each of them
    refine_spread: float = 0.15  # relative size of the second stage's steps
    batch_variants: int = 170  # variants per engine call (x 6 runs)
    seed: int = 0
    dt: float = 1e-3
    fine_dt: float = 1e-5  # the best variant is re-run at this step (0: not)
    fine_batch_variants: int = 0  # variants per engine call at fine_dt (0: every re-ranked one in one call)
    schedule: str | None = None  # the engine's schedule of each call (jilc.run_ilc's schedule; None: the planner's)
    eps: float = 0.3
    mu: float = 0.005
    max_iterations: int = 40  # a variant slower than this is far from the paper (its counts are <= 20)
    penalty: float = 5.0  # score = distance + penalty x failed claims

    def check(self) -> None:
        for key in ("samples", "batch_variants", "max_iterations"):
            if not (isinstance(getattr(self, key), int) and getattr(self, key) >= 1):
                raise ValueError(f"calibration.{key}: must be an integer >= 1, got {getattr(self, key)!r}")
        if not (isinstance(self.fine_batch_variants, int) and self.fine_batch_variants >= 0):
            raise ValueError(f"calibration.fine_batch_variants: must be an integer >= 0, got {self.fine_batch_variants!r}")
        if self.schedule not in (None, "lockstep", "queue"):
            raise ValueError(f"calibration.schedule: must be null, 'lockstep' or 'queue', got {self.schedule!r}")
        for key in ("refine_best", "refine_per"):
            if not (isinstance(getattr(self, key), int) and getattr(self, key) >= 0):
                raise ValueError(f"calibration.{key}: must be an integer >= 0, got {getattr(self, key)!r}")
        if not (math.isfinite(self.refine_spread) and self.refine_spread > 0):
            raise ValueError(f"calibration.refine_spread: must be > 0, got {self.refine_spread!r}")


class Evaluation(NamedTuple):
    """Variants with their models' rho and scores."""

    variants: Variants
    rho: np.ndarray  # (V,)
    reached: np.ndarray  # (V,) bool, the estimate reaches the target rho
    scores: Scores
    stage: np.ndarray  # (V,) int, 1 or 2
    factors: np.ndarray  # (V, 3, n) the estimate's final mass, COM, inertia factors (Models.factors)


def _repeat(robot: Robot, k: int) -> Robot:
    """Each variant's robot k times (run-major: variant v's runs are v*k .. v*k + k - 1)."""
    return Robot(*[np.repeat(np.asarray(getattr(robot, f)), k, axis=0) if np.ndim(getattr(robot, f)) == d + 1
                   else np.asarray(getattr(robot, f)) for f, d in FIELD_NDIM.items()])


def _paper_runs(V: int):
    gains = stack_gains([paper_gains(s) for _ in range(V) for s, _ in PAPER_RUNS])
    return gains, [a for _ in range(V) for _, a in PAPER_RUNS]


def evaluate(space: Space, settings: Settings, v: Variants, *, dt: float | None = None,
             progress: Callable | None = None) -> tuple:
    """Scores of the variants ``v`` (one engine call per ``batch_variants``).

    Returns (rho (V,), reached (V,), Scores, engine results of each call, factors (V, 3, n)).
    """
    V, k = len(v.radius), RUNS_PER_VARIANT
    dt = settings.dt if dt is None else dt
    parts, results = [], []
    for start in range(0, V, settings.batch_variants):
        chunk = v.take(slice(start, start + settings.batch_variants))
        m = models(space, chunk)
        c = len(chunk.radius)
        gains, algos = _paper_runs(c)
        res = run_ilc(_repeat(m.robot, k), _repeat(m.estimate, k), gains, algos, dt=dt,
                      max_iterations=settings.max_iterations, eps=settings.eps, mu=settings.mu,
                      bounds=(np.repeat(m.q_min, k, axis=0), np.repeat(m.q_max, k, axis=0)),
                      disturbance_scale=np.repeat(chunk.scale, k),
                      disturbance_placement=[PLACEMENTS[i] for i in np.repeat(chunk.placement, k)],
                      schedule=settings.schedule)
        K = res.cut.shape[1]
        s = score(res.iterations.reshape(c, k), res.converged.reshape(c, k), res.cut.reshape(c, k, K),
                  res.stop_joint.reshape(c, k, K), max_iterations=settings.max_iterations,
                  penalty=settings.penalty)
        parts.append((m.rho, m.reached, s, m.factors()))
        results.append(res)
        if progress is not None:
            progress(min(start + c, V), V)
    rho = np.concatenate([p[0] for p in parts])
    reached = np.concatenate([p[1] for p in parts])
    scores = Scores(*[np.concatenate([p[2][i] for p in parts]) for i in range(len(Scores._fields))])
    return rho, reached, scores, results, np.concatenate([p[3] for p in parts])


def rank(e: Evaluation) -> np.ndarray:
    """Variant indices, best first: lowest score among those that reach the target rho."""
    key = np.where(e.reached, e.scores.score, np.inf)
    return np.lexsort((e.scores.distance, key))


def calibrate(space: Space, settings: Settings, *, progress: Callable | None = None,
              done: Evaluation | None = None, on_batch: Callable | None = None) -> Evaluation:
    """The two-stage search: ``samples`` variants drawn from ``space``, then
    ``refine_best`` x ``refine_per`` around the best of them.

    ``done`` is a partial evaluation to resume from (its variants are not run again);
    ``on_batch(evaluation)`` is called after every engine call with all results so far.
    """
    space.check()
    settings.check()
    rng = np.random.default_rng(settings.seed)
    first = draw(space, settings.samples, rng)
    evaluation = done

    def run(stage: int, v: Variants):
        nonlocal evaluation
        have = 0 if evaluation is None else int((evaluation.stage == stage).sum())
        for start in range(have, len(v.radius), settings.batch_variants):
            chunk = v.take(slice(start, start + settings.batch_variants))
            rho, reached, s, _, factors = evaluate(space, settings, chunk)
            part = Evaluation(chunk, rho, reached, s, np.full(len(rho), stage), factors)
            evaluation = part if evaluation is None else _concat(evaluation, part)
            if on_batch is not None:
                on_batch(evaluation)
            if progress is not None:
                progress(stage, min(start + len(rho), len(v.radius)), len(v.radius))

    run(1, first)
    if settings.refine_best and settings.refine_per:
        stage1 = _select(evaluation, evaluation.stage == 1)
        best = stage1.variants.take(rank(stage1)[: settings.refine_best])
        run(2, perturb(space, best, settings.refine_per, settings.refine_spread,
                       np.random.default_rng(settings.seed + 1)))
    return evaluation


def _concat(a: Evaluation, b: Evaluation) -> Evaluation:
    return Evaluation(Variants.concat([a.variants, b.variants]), np.concatenate([a.rho, b.rho]),
                      np.concatenate([a.reached, b.reached]),
                      Scores(*[np.concatenate([x, y]) for x, y in zip(a.scores, b.scores)]),
                      np.concatenate([a.stage, b.stage]), np.concatenate([a.factors, b.factors]))


def _select(e: Evaluation, mask) -> Evaluation:
    idx = np.flatnonzero(mask)
    return Evaluation(e.variants.take(idx), e.rho[idx], e.reached[idx],
                      Scores(*[x[idx] for x in e.scores]), e.stage[idx], e.factors[idx])
