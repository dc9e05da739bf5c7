"""One measured trial for the step-wise API, and its checks.

A :class:`Trial` is what a robot (or another simulator) hands back after running
u_k + u_fb: the time stamps of its samples, the measured positions and, where the
sensor measures them exactly, velocities and accelerations; and the index of the
sample where the trial was stopped (the sample the monitor flagged, which is
measured), or None if it ran to T. :func:`check_trial` is the one validation: every
failure is a one-line ``ValueError`` naming the field (``trial.q: ...``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Trial", "check_trial"]


class Trial(NamedTuple):
    """One measured trial on the grid t_j = j dt_eff, j = 0..N (m samples).

    Attributes:
      t: (m,) time stamps [s] (any origin), strictly increasing.
      q: (m, n) measured positions y_j [rad].
      stop: the sample where the trial stopped (measured), None: ran to T (m = N + 1).
      qd: (m, n) measured y'_j (exact sensors); None: estimated.
      qdd: (m, n) measured y''_j (exact sensors); None: estimated.
    """

    t: np.ndarray  # (m,) time stamps [s] (any origin), strictly increasing
    q: np.ndarray  # (m, n) measured positions y_j [rad]
    stop: int | None = None  # the sample where the trial stopped (measured), None: ran to T (m = N + 1)
    qd: np.ndarray | None = None  # (m, n) measured y'_j (exact sensors); None: estimated
    qdd: np.ndarray | None = None  # (m, n) measured y''_j (exact sensors); None: estimated


def check_trial(trial: Trial, N: int, n: int, dt: float) -> Trial:
    """``trial`` with float64 arrays, or a one-line ValueError naming the bad field.

    Checks: the stop index is an integer in [0, N] or None; m = N + 1 samples without
    a stop, stop + 1 <= m <= N + 1 with one; finite, strictly increasing time stamps,
    each within dt/2 of the grid (t_j - t_0 against j dt); finite positions (and
    rates, where given) of shape (m, n).
    """
    stop = trial.stop
    if stop is not None:
        if isinstance(stop, bool) or not isinstance(stop, (int, np.integer)) or not 0 <= stop <= N:
            raise ValueError(f"trial.stop: must be None or an integer sample index in [0, N={N}], got {stop!r}")
        stop = int(stop)
    t = np.asarray(trial.t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"trial.t: expected shape (m,), got {t.shape}")
    m = t.shape[0]
    low = N + 1 if stop is None else stop + 1
    if not low <= m <= N + 1:
        want = f"N + 1 = {N + 1}" if stop is None else f"between stop + 1 = {low} and N + 1 = {N + 1}"
        raise ValueError(f"trial.t: {m} samples, expected {want}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"trial.t: non-finite time stamp at sample {int(np.argmin(np.isfinite(t)))}")
    if m > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"trial.t: not strictly increasing at sample {int(np.argmin(np.diff(t) > 0)) + 1}")
    off = np.abs((t - t[0]) - np.arange(m) * dt)
    if np.any(off > 0.5 * dt):
        j = int(np.argmax(off))
        raise ValueError(f"trial.t: sample {j} at {t[j] - t[0]:.6g} s is off the grid j dt = {j * dt:.6g} s by more "
                         f"than dt/2")
    out = {}
    for name in ("q", "qd", "qdd"):
        a = getattr(trial, name)
        if a is None:
            out[name] = None
            continue
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (m, n):
            raise ValueError(f"trial.{name}: expected shape {(m, n)}, got {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            j, i = np.argwhere(bad)[0]
            raise ValueError(f"trial.{name}: non-finite value {a[j, i]!r} at sample {j}, joint {i}")
        out[name] = a
    return Trial(t=t, stop=stop, **out)
