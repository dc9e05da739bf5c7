"""Scoring a model variant against the paper: iteration distance and the seven claims.

A variant's six paper runs are gain sets 1-3 x (BEA, CO), in that order. The claims
(docs/model.md#8-the-papers-reported-results), each a column of ``Scores.claims``:

1. CO needs fewer iterations than BEA for every gain set;
2. both algorithms reach mu with the disturbance on (every run converges);
3. set 2 (higher feedback gains) has fewer BEA cut trials than set 1, and no more
   CO cut trials;
4. set 2 (lower learning gains) needs more iterations than set 1, for both;
5. the joint that cuts most BEA trials is joint 3 for sets 1 and 2, joint 2 for set 3;
6. set 3 (per-joint gains) needs fewer iterations than sets 1 and 2, for both;
7. with the disturbance off, every count is within max(2, 20 %) of the count with it.

Claims 1-6 enter the score; claim 7 needs six more runs (the disturbance off) and is
a held-out check: it is evaluated where those runs are given and never enters the score.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PAPER_RUNS", "PAPER_ITERATIONS", "PAPER_MAIN_JOINT", "PAPER_SET1_FINAL", "CLAIM_NAMES", "SCORED",
           "Scores", "score", "disturbance_claim", "within_goal", "GOAL_TOLERANCE"]

PAPER_RUNS = (("set1", "bea"), ("set1", "co"), ("set2", "bea"), ("set2", "co"), ("set3", "bea"), ("set3", "co"))
PAPER_ITERATIONS = np.array([19, 13, 20, 16, 13, 9])  # in the order of PAPER_RUNS
PAPER_MAIN_JOINT = np.array([2, 2, 1])  # 0-based joint that cuts most BEA trials, sets 1-3
# Final max |e_i| of set 1 as the paper prints them (section 3.1): rows BEA, CO; joints 1-3.
PAPER_SET1_FINAL = np.array([[5.964584554207877e-4, 0.002605102606072, 0.003707387054551],
                             [1.224670704455836e-4, 3.931029416956999e-4, 0.003784062605802]])
CLAIM_NAMES = ("co_fewer_iterations", "all_converge", "set2_fewer_bea_cuts", "set2_more_iterations",
               "paper_stop_joints", "set3_fewest_iterations", "disturbance_little_effect")
SCORED = 6  # claims 1..SCORED enter the score; the rest are held out
GOAL_TOLERANCE = 2  # the goal: every count within this of the paper's, every claim held
DISTURBANCE_TOLERANCE = (2, 0.2)  # claim 7: |off - on| <= max(2, 0.2 x on)


class Scores(NamedTuple):
    """Scores of V variants."""

    iterations: np.ndarray  # (V, 6) the iteration count of each paper run (max_iterations if not converged)
    converged: np.ndarray  # (V, 6) bool
    cut_trials: np.ndarray  # (V, 6)
    main_joint: np.ndarray  # (V, 3) the joint that cut most BEA trials per set (-1: none, or a tie)
    claims: np.ndarray  # (V, 7) bool, claims 1-7 (7: False where not evaluated)
    distance: np.ndarray  # (V,) sum |jilc - paper| over the six iteration counts
    score: np.ndarray  # (V,) distance + penalty x scored claims that fail (lower is better)


def _main_joint(stop_joints: np.ndarray, cut: np.ndarray, n: int) -> np.ndarray:
    """(V,) joint with strictly the most cut trials (-1 if none, or tied)."""
    counts = np.stack([((stop_joints == i) & cut).sum(axis=-1) for i in range(n)], axis=-1)
    best = counts.argmax(axis=-1)
    top = np.take_along_axis(counts, best[:, None], axis=-1)[:, 0]
    unique = (counts == top[:, None]).sum(axis=-1) == 1
    return np.where((top > 0) & unique, best, -1)


def disturbance_claim(iterations, iterations_off) -> np.ndarray:
    """Claim 7, (V,) bool: each of the six counts with the disturbance off is within
    max(2, 20 %) of the count with it (the paper: the disturbance "didn't have
    significant impact to convergence speed", against its reference [14])."""
    on, off = np.asarray(iterations), np.asarray(iterations_off)
    absolute, relative = DISTURBANCE_TOLERANCE
    return (np.abs(off - on) <= np.maximum(absolute, relative * on)).all(axis=-1)


def score(iterations, converged, cut, stop_joint, *, max_iterations: int, penalty: float = 5.0,
          iterations_off=None, converged_off=None) -> Scores:
    """Scores from the per-run results of V variants x 6 runs.

    Args:
      iterations, converged: (V, 6) as in :class:`jilc.IlcResult`.
      cut, stop_joint: (V, 6, K) per-trial histories (padding: cut False).
      max_iterations: the count charged to a run that did not converge.
      penalty: added to the distance for each scored claim (1-6) that fails.
      iterations_off, converged_off: (V, 6) the same runs with the disturbance off, for
        claim 7 (None: claim 7 is not evaluated and reads False).

    Returns:
      The :class:`Scores`.
    """
    iterations = np.where(converged, iterations, max_iterations)
    cut = np.asarray(cut, bool)
    cuts = cut.sum(axis=-1)
    n = int(max(np.max(stop_joint, initial=0) + 1, 3))
    main = np.stack([_main_joint(stop_joint[:, 2 * s], cut[:, 2 * s], n) for s in range(3)], axis=-1)
    bea, co = iterations[:, 0::2], iterations[:, 1::2]
    if iterations_off is None:
        held_out = np.zeros(len(iterations), bool)
    else:
        off = np.where(converged_off, iterations_off, max_iterations)
        held_out = disturbance_claim(iterations, off)
    claims = np.stack([
        (co < bea).all(axis=-1),
        converged.all(axis=-1),
        (cuts[:, 2] < cuts[:, 0]) & (cuts[:, 3] <= cuts[:, 1]),
        (bea[:, 1] > bea[:, 0]) & (co[:, 1] > co[:, 0]),
        (main == PAPER_MAIN_JOINT).all(axis=-1),
        (bea[:, 2] < bea[:, :2].min(axis=-1)) & (co[:, 2] < co[:, :2].min(axis=-1)),
        held_out,
    ], axis=-1)
    distance = np.abs(iterations - PAPER_ITERATIONS).sum(axis=-1)
    total = distance + penalty * (SCORED - claims[:, :SCORED].sum(axis=-1))
    return Scores(iterations, np.asarray(converged, bool), cuts, main, claims, distance, total)


def within_goal(s: Scores, *, claims: int = SCORED) -> np.ndarray:
    """(V,) bool: every count within GOAL_TOLERANCE of the paper's and claims 1..``claims`` held."""
    return (np.abs(s.iterations - PAPER_ITERATIONS).max(axis=-1) <= GOAL_TOLERANCE) & s.claims[:, :claims].all(axis=-1)
