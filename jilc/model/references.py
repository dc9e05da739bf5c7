"""References and disturbances beyond the paper's (docs/model.md#10-references-and-disturbances-from-config).

* :class:`Sines`: per-joint sums of sinusoids, q_d,i(t) = o_i + sum_m a_im sin(w_im t + phi_im).
* :class:`SinesDisturbance`: the same sum as a disturbance eta(t) (its ``__call__`` returns eta only).
* :class:`Waypoints`: the minimum-jerk spline through waypoints (a C4 piecewise quintic,
  at rest at its first and last waypoint), built by :func:`waypoints` or from a CSV
  file by :func:`load_waypoints_csv`.

Each is a frozen dataclass of tuples: hashable and equal by value, so it can be the
engine's static ``reference`` / ``disturbance`` (``Static``) and the same values do
not compile twice. Each evaluates on NumPy input with NumPy (float64, as the CO box
and the result files need) and on JAX input (traced times inside the engine) with
jax.numpy in the times' dtype; q_d, q_d', q_d'' are analytic.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

__all__ = ["Sines", "SinesDisturbance", "Waypoints", "sines", "waypoints", "load_waypoints_csv",
           "PAPER_SINES", "PAPER_WAYPOINTS", "PAPER_ETA3_SINES"]

# q_d of (3.3) as sums of sines: 4 sin t, 2 cos t = 2 sin(t + pi/2), 0.8 cos 2t = 0.8 sin(2t + pi/2).
PAPER_SINES = dict(amplitudes=((4.0,), (2.0,), (0.8,)), frequencies=((1.0,), (1.0,), (2.0,)),
                   phases=((0.0,), (math.pi / 2,), (math.pi / 2,)), offsets=(0.0, 0.0, 0.0))
# q_d of (3.3) at t = 0, pi/2, pi, 3 pi/2, 2 pi: the default waypoints.
PAPER_WAYPOINTS = dict(times=(0.0, math.pi / 2, math.pi, 1.5 * math.pi, 2.0 * math.pi),
                       positions=((0.0, 2.0, 0.8), (4.0, 0.0, -0.8), (0.0, -2.0, 0.8),
                                  (-4.0, 0.0, -0.8), (0.0, 2.0, 0.8)))
# eta_3 of (3.7), 0.5 (1 - cos 2t) = 0.5 + 0.5 sin(2t - pi/2): the default sines disturbance, on every joint.
PAPER_ETA3_SINES = dict(amplitudes=0.5, frequencies=2.0, phases=-math.pi / 2, offsets=0.5)


def _xp(t):
    """NumPy for NumPy (or Python) input, jax.numpy for a JAX array or tracer."""
    return np if isinstance(t, (np.ndarray, np.generic, float, int)) else jnp


def _const(xp, value, t):
    """A constant of the signal, in the times' dtype under jax.numpy (float32 runs stay float32)."""
    if xp is np:
        return np.asarray(value, dtype=np.float64)
    dtype = t.dtype if jnp.issubdtype(t.dtype, jnp.floating) else None
    return jnp.asarray(value, dtype=dtype)


def _nested(a: np.ndarray) -> tuple:
    return tuple(_nested(x) for x in a) if a.ndim > 1 else tuple(float(x) for x in a)


def _finite(a: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")


@dataclass(frozen=True)
class Sines:
    """q_d,i(t) = offsets_i + sum_m amplitudes_im sin(frequencies_im t + phases_im), and its
    exact first and second derivatives. Build it with :func:`sines` (shapes checked)."""

    amplitudes: tuple  # (n, m) [rad] (a reference) or [N m] / [rad/s^2] / [rad] (a disturbance)
    frequencies: tuple  # (n, m) angular frequencies [rad/s]
    phases: tuple  # (n, m) [rad]
    offsets: tuple  # (n,)

    @property
    def n(self) -> int:
        return len(self.offsets)

    def derivatives(self, t) -> tuple:
        """(s, s', s'') at times ``t`` (any shape S), each of shape S + (n,)."""
        xp = _xp(t)
        t = _const(xp, t, t) if xp is np else t
        a, w, phi, o = (_const(xp, x, t) for x in (self.amplitudes, self.frequencies, self.phases, self.offsets))
        arg = t[..., None, None] * w + phi  # S + (n, m)
        s, c = xp.sin(arg), xp.cos(arg)
        return (o + xp.sum(a * s, axis=-1), xp.sum(a * w * c, axis=-1), -xp.sum(a * w * w * s, axis=-1))

    def __call__(self, t) -> tuple:
        """(q_d, q_d', q_d'') at ``t``: the engine's reference signature."""
        return self.derivatives(t)


@dataclass(frozen=True)
class SinesDisturbance(Sines):
    """A sum of sines as the disturbance eta(t) (the engine's disturbance signature);
    :meth:`derivatives` gives (eta, eta', eta'')."""

    def __call__(self, t):
        return self.derivatives(t)[0]


def sines(amplitudes, frequencies, phases=0.0, offsets=0.0, *, n: int | None = None, prefix: str = "",
          disturbance: bool = False) -> Sines:
    """A :class:`Sines` (or, with ``disturbance``, a :class:`SinesDisturbance`) from
    array-likes, each checked.

    Args:
      amplitudes: (n, m), or (n,) for one sine per joint, or a number (the same on every
        joint; needs ``n``).
      frequencies, phases: a number or the shape of ``amplitudes`` [rad/s], [rad].
      offsets: a number or (n,).
      n: the number of joints, if known (a mismatch is an error).
      prefix: put in front of the argument names in error messages (e.g. ``"reference."``).
    """
    a = np.asarray(amplitudes, dtype=np.float64)
    if a.ndim == 0:
        if n is None:
            raise ValueError(f"{prefix}amplitudes: a number needs n (the number of joints)")
        a = np.full((n, 1), float(a))
    elif a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] == 0 or (n is not None and a.shape[0] != n):
        want = "n" if n is None else str(n)
        raise ValueError(f"{prefix}amplitudes: expected a number, a list of {want} or {want} lists of m "
                         f"(one row per joint), got shape {np.shape(amplitudes)}")
    rows = a.shape[0]
    out = {"amplitudes": a}
    for name, value in (("frequencies", frequencies), ("phases", phases)):
        v = np.asarray(value, dtype=np.float64)
        if v.ndim == 1 and a.shape[1] == 1:
            v = v[:, None]
        if v.shape not in ((), a.shape):
            raise ValueError(f"{prefix}{name}: expected a number or the shape of amplitudes "
                             f"{list(a.shape) if a.shape[1] > 1 else [rows]}, got shape {list(v.shape)}")
        out[name] = np.broadcast_to(v, a.shape)
    o = np.asarray(offsets, dtype=np.float64)
    if o.shape not in ((), (rows,)):
        raise ValueError(f"{prefix}offsets: expected a number or a list of {rows}, got shape {list(o.shape)}")
    out["offsets"] = np.broadcast_to(o, (rows,))
    for name, v in out.items():
        _finite(v, prefix + name)
    cls = SinesDisturbance if disturbance else Sines
    return cls(**{k: _nested(v) for k, v in out.items()})


# --- the minimum-jerk spline --------------------------------------------------------------


def _hermite(h: np.ndarray) -> np.ndarray:
    """(S, 6, 6): the quintic on [0, h] from its end data, c = H (p0, v0, a0, p1, v1, a1),
    p(tau) = sum_r c_r tau^r (the end values of p, p' and p'' fix the quintic)."""
    h = np.asarray(h, dtype=np.float64)[:, None]
    H = np.zeros(h.shape[:1] + (6, 6))
    H[:, 0, 0], H[:, 1, 1], H[:, 2, 2] = 1.0, 1.0, 0.5
    # c3, c4, c5 from P = p1 - p0 - v0 h - a0 h^2/2, V = v1 - v0 - a0 h, A = a1 - a0:
    # c3 = (20 P - 8 V h + A h^2) / (2 h^3), c4 = (-30 P + 14 V h - 2 A h^2) / (2 h^4),
    # c5 = (12 P - 6 V h + A h^2) / (2 h^5).
    P = np.concatenate([-np.ones_like(h), -h, -0.5 * h**2, np.ones_like(h), 0 * h, 0 * h], axis=1)
    V = np.concatenate([0 * h, -np.ones_like(h), -h, 0 * h, np.ones_like(h), 0 * h], axis=1)
    A = np.concatenate([0 * h, 0 * h, -np.ones_like(h), 0 * h, 0 * h, np.ones_like(h)], axis=1)
    for r, (cp, cv, ca) in zip((3, 4, 5), ((20, -8, 1), (-30, 14, -2), (12, -6, 1))):
        H[:, r] = (cp * P + cv * V * h + ca * A * h**2) / (2.0 * h ** r)
    return H


def _derivative_rows(h: np.ndarray, order: int, at_end: bool) -> np.ndarray:
    """(S, 6): the ``order``-th derivative at tau = 0 or h as a row on the end data."""
    r = np.arange(6)
    tau = np.asarray(h, dtype=np.float64)[:, None] if at_end else np.zeros((len(h), 1))
    fall = np.array([math.perm(int(k), order) if k >= order else 0 for k in r], dtype=np.float64)
    powers = np.where(r >= order, tau ** np.maximum(r - order, 0), 0.0)
    return np.einsum("sr,srj->sj", fall * powers, _hermite(h))


def _interior_derivatives(h: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(k, 2, n): (q', q'') at every waypoint, zero at the ends, from the continuity of
    q''' and q'''' at the k - 2 interior ones (a block-tridiagonal system, solved by
    block elimination: 2x2 blocks, one right-hand side per joint)."""
    k, n = y.shape
    out = np.zeros((k, 2, n))
    if k == 2:
        return out
    rows = {(o, e): _derivative_rows(h, o, e) for o in (3, 4) for e in (False, True)}
    # At interior waypoint i (1..k-2): d^o p_{i-1}(h_{i-1}) - d^o p_i(0) = 0, o = 3, 4.
    # Segment s's end data (p_s, v_s, a_s, p_{s+1}, v_{s+1}, a_{s+1}); unknowns x_i = (v_i, a_i).
    m = k - 2
    L, D, U, rhs = (np.zeros((m, 2, 2)), np.zeros((m, 2, 2)), np.zeros((m, 2, 2)), np.zeros((m, 2, n)))
    for row, o in enumerate((3, 4)):
        left, right = rows[(o, True)][:-1], rows[(o, False)][1:]  # segments i-1 and i, i = 1..k-2
        L[:, row] = left[:, 1:3]
        D[:, row] = left[:, 4:6] - right[:, 1:3]
        U[:, row] = -right[:, 4:6]
        rhs[:, row] = -(left[:, 0:1] * y[:-2] + left[:, 3:4] * y[1:-1]
                        - right[:, 0:1] * y[1:-1] - right[:, 3:4] * y[2:])
    # Forward elimination, then back substitution (x_0 = x_{k-1} = 0 are the rest conditions).
    Dp, rp = D.copy(), rhs.copy()
    for i in range(1, m):
        f = L[i] @ np.linalg.inv(Dp[i - 1])
        Dp[i] = D[i] - f @ U[i - 1]
        rp[i] = rhs[i] - f @ rp[i - 1]
    x = np.zeros((m, 2, n))
    x[-1] = np.linalg.solve(Dp[-1], rp[-1])
    for i in range(m - 2, -1, -1):
        x[i] = np.linalg.solve(Dp[i], rp[i] - U[i] @ x[i + 1])
    out[1:-1] = x
    return out


@dataclass(frozen=True)
class Waypoints:
    """The minimum-jerk spline through waypoints: piecewise quintic, C4, at rest (q' = q''
    = 0) at the first and last waypoint, held at the last one after its time. Build it
    with :func:`waypoints`."""

    times: tuple  # (k,) [s], times[0] = 0, strictly increasing
    coefficients: tuple  # (k-1, 6, n): segment s is sum_r c_sr (t - times[s])^r

    @property
    def n(self) -> int:
        return len(self.coefficients[0][0])

    def __call__(self, t) -> tuple:
        """(q_d, q_d', q_d'') at times ``t`` (any shape S), each of shape S + (n,)."""
        xp = _xp(t)
        t = _const(xp, t, t) if xp is np else t
        knots, C = _const(xp, self.times, t), _const(xp, self.coefficients, t)
        s = xp.clip(xp.searchsorted(knots[1:-1], t, side="right"), 0, len(self.times) - 2)
        tau = (xp.clip(t, knots[0], knots[-1]) - knots[s])[..., None]  # S + (1,)
        c = C[s]  # S + (6, n)
        q = qd = qdd = 0.0
        for r in range(5, -1, -1):  # Horner's rule for p, p', p''
            q = q * tau + c[..., r, :]
            if r >= 1:
                qd = qd * tau + r * c[..., r, :]
            if r >= 2:
                qdd = qdd * tau + r * (r - 1) * c[..., r, :]
        return q, qd, qdd


def waypoints(times, positions, *, n: int | None = None, prefix: str = "") -> Waypoints:
    """The minimum-jerk spline through ``positions`` (k, n) at ``times`` (k,), k >= 2,
    times[0] = 0 and strictly increasing (docs/model.md#10-references-and-disturbances-from-config)."""
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(positions, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"{prefix}times: expected a list of k >= 2 times, got shape {list(t.shape)}")
    if y.ndim != 2 or y.shape[0] != t.shape[0] or (n is not None and y.shape[1] != n):
        raise ValueError(f"{prefix}positions: expected {t.shape[0]} rows (one per time) of "
                         f"{'n' if n is None else n} joint angles, got shape {list(y.shape)}")
    _finite(t, prefix + "times")
    _finite(y, prefix + "positions")
    if t[0] != 0.0:
        raise ValueError(f"{prefix}times: must start at 0 (the trial's start), got {float(t[0])!r}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(f"{prefix}times: must increase strictly, got {float(t[i])!r} then {float(t[i + 1])!r}")
    ends = _interior_derivatives(steps, y)  # (k, 2, n)
    data = np.concatenate([y[:-1, None], ends[:-1], y[1:, None], ends[1:]], axis=1)  # (k-1, 6, n)
    coefficients = np.einsum("srj,sjn->srn", _hermite(steps), data)
    return Waypoints(times=_nested(t), coefficients=_nested(coefficients))


def load_waypoints_csv(path, n: int | None = None, prefix: str = "") -> tuple:
    """(times (k,), positions (k, n)) from a CSV file of columns t, q1..qn (one optional
    header line); errors name ``prefix + "csv"``."""
    key = f"{prefix}csv"
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{key}: no such file {str(path)!r}")
    with p.open(newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(x.strip() for x in r)]
    if rows and not _numeric(rows[0]):
        rows = rows[1:]  # a header line
    if not rows:
        raise ValueError(f"{key}: no rows of numbers in {str(path)!r}")
    width = len(rows[0]) if n is None else n + 1
    for i, r in enumerate(rows):
        if len(r) != width:
            want = f"{width} columns (t, q1..q{width - 1})"
            raise ValueError(f"{key}: expected {want}, got {len(r)} in row {i + 1} of {str(path)!r}")
        if not _numeric(r):
            raise ValueError(f"{key}: row {i + 1} of {str(path)!r} is not numbers: {r}")
    a = np.asarray([[float(x) for x in r] for r in rows])
    if a.shape[1] < 2:
        raise ValueError(f"{key}: expected columns t, q1..qn, got {a.shape[1]} column in {str(path)!r}")
    return a[:, 0], a[:, 1:]


def _numeric(row) -> bool:
    try:
        [float(x) for x in row]
    except ValueError:
        return False
    return True
