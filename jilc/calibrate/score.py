"""Scoring a model variant against the paper: iteration distance and the five claims.

A variant's six paper runs are gain sets 1-3 x (BEA, CO), in that order. The claims
(docs/model.md#8-the-papers-reported-results):

1. CO needs fewer iterations than BEA for every gain set;
2. both algorithms reach mu with the disturbance on (every run converges);
3. set 2 (higher feedback gains) has fewer BEA cut trials than set 1, and no more
   CO cut trials;
4. set 2 (lower learning gains) needs more iterations than set 1, for both;
5. the joint that cuts most BEA trials is joint 3 for sets 1 and 2, joint 2 for set 3.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PAPER_RUNS", "PAPER_ITERATIONS", "PAPER_MAIN_JOINT", "Scores", "score"]

PAPER_RUNS = (("set1", "bea"), ("set1", "co"), ("set2", "bea"), ("set2", "co"), ("set3", "bea"), ("set3", "co"))
PAPER_ITERATIONS = np.array([19, 13, 20, 16, 13, 9])  # in the order of PAPER_RUNS
PAPER_MAIN_JOINT = np.array([2, 2, 1])  # 0-based joint that cuts most BEA trials, sets 1-3
CLAIMS = 5


class Scores(NamedTuple):
    """Scores of V variants."""

    iterations: np.ndarray  # (V, 6) the iteration count of each paper run (max_iterations if not converged)
    converged: np.ndarray  # (V, 6) bool
    cut_trials: np.ndarray  # (V, 6)
    main_joint: np.ndarray  # (V, 3) the joint that cut most BEA trials per set (-1: none, or a tie)
    claims: np.ndarray  # (V, 5) bool, claims 1-5
    distance: np.ndarray  # (V,) sum |jilc - paper| over the six iteration counts
    score: np.ndarray  # (V,) distance + penalty x claims that fail (lower is better)


def _main_joint(stop_joints: np.ndarray, cut: np.ndarray, n: int) -> np.ndarray:
    """(V,) joint with strictly the most cut trials (-1 if none, or tied)."""
    counts = np.stack([((stop_joints == i) & cut).sum(axis=-1) for i in range(n)], axis=-1)
    best = counts.argmax(axis=-1)
    top = np.take_along_axis(counts, best[:, None], axis=-1)[:, 0]
    unique = (counts == top[:, None]).sum(axis=-1) == 1
    return np.where((top > 0) & unique, best, -1)


def score(iterations, converged, cut, stop_joint, *, max_iterations: int, penalty: float = 5.0) -> Scores:
    """Scores from the per-run results of V variants x 6 runs.

    Args:
      iterations, converged: (V, 6) as in :class:`jilc.IlcResult`.
      cut, stop_joint: (V, 6, K) per-trial histories (padding: cut False).
      max_iterations: the count charged to a run that did not converge.
      penalty: added to the distance for each claim that fails.
    """
    iterations = np.where(converged, iterations, max_iterations)
    cut = np.asarray(cut, bool)
    cuts = cut.sum(axis=-1)
    n = int(max(np.max(stop_joint, initial=0) + 1, 3))
    main = np.stack([_main_joint(stop_joint[:, 2 * s], cut[:, 2 * s], n) for s in range(3)], axis=-1)
    bea, co = iterations[:, 0::2], iterations[:, 1::2]
    claims = np.stack([
        (co < bea).all(axis=-1),
        converged.all(axis=-1),
        (cuts[:, 2] < cuts[:, 0]) & (cuts[:, 3] <= cuts[:, 1]),
        (bea[:, 1] > bea[:, 0]) & (co[:, 1] > co[:, 0]),
        (main == PAPER_MAIN_JOINT).all(axis=-1),
    ], axis=-1)
    distance = np.abs(iterations - PAPER_ITERATIONS).sum(axis=-1)
    total = distance + penalty * (CLAIMS - claims.sum(axis=-1))
    return Scores(iterations, np.asarray(converged, bool), cuts, main, claims, distance, total)
