"""The tuner's objective: per-joint gains from free parameters, K surrogate ILC iterations.

The gains are kept positive: gain = g_start * softplus(theta) / log 2, so theta = 0 is
the start set and every gain stays > 0 whatever Adam does. The objective of a theta
is the mean over the problem's B runs (algorithms x true robots, one vmapped batch)
of

    sum_k [ log S_k + cut_penalty * c_k ]

over the K surrogate iterations (:mod:`jilc.tune.surrogate`): S_k the soft max of
the tracking error of trial k, c_k its soft cut weight. Faster learning lowers every
S_k after the first; the log makes each decade of error count the same, as each
iteration of a geometric convergence does.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.gains import GAIN_FIELDS, Gains
from .surrogate import Problem, SurrogateSettings, run_iterations

__all__ = ["gains_of", "theta_of", "objective", "objective_terms", "diag_gains"]

_LOG2 = math.log(2.0)


def diag_gains(g: Gains) -> dict:
    """Gains -> dict of per-joint diagonals (n,) (the tuner tunes diagonal gains)."""
    out = {}
    for f in GAIN_FIELDS:
        m = np.asarray(getattr(g, f), dtype=np.float64)
        out[f] = np.diag(m).copy() if m.ndim == 2 else m.copy()
    return out


def gains_of(theta, start: dict) -> dict:
    """The gains of free parameters ``theta`` ((4, n), rows Kp, Kv, Lp, Lv): start x softplus / log 2."""
    return {f: jnp.asarray(start[f]) * jax.nn.softplus(theta[i]) / _LOG2 for i, f in enumerate(GAIN_FIELDS)}


def theta_of(gains: dict, start: dict) -> np.ndarray:
    """The inverse of :func:`gains_of` (gains > 0)."""
    rows = []
    for f in GAIN_FIELDS:
        x = np.asarray(gains[f], np.float64) / np.asarray(start[f], np.float64) * _LOG2
        rows.append(x + np.log(-np.expm1(-x)))  # softplus^-1(x) = x + log(1 - e^-x)
    return np.stack(rows)


def objective_terms(theta, problem: Problem, s: SurrogateSettings, start: dict):
    """(objective, Iterate (K, B)) of one theta (4, n)."""
    out = run_iterations(problem, s, gains_of(theta, start))
    per_run = jnp.sum(out.log_error + s.cut_penalty * out.cut, axis=0)  # (B,)
    return jnp.mean(per_run), out


def objective(theta, problem: Problem, s: SurrogateSettings, start: dict):
    """The scalar objective of one theta (4, n) (see the module doc)."""
    return objective_terms(theta, problem, s, start)[0]
