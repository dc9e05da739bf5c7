"""The Q filter on a learning law (docs/laws.md#the-q-filter):

    u_{k+1} = Q(u_k + step),

with Q a zero-phase Butterworth low-pass of order 1 or 2 and cutoff f_c [Hz] along
the sample axis, run forward and backward over the whole updated grid t_0..t_N
(between trials, so it may be non-causal). The updated grid is the law's: u_k +
step for j < j*, u_k from j* on; Q filters all of it, so samples from j* on change
too.

The forward-backward pass is scipy.signal.filtfilt's default: odd extension by
3 (order + 1) samples at each end, the filter's steady state (lfilter_zi) scaled by
the first sample as each pass's initial state, the direct form II transposed
recursion. The coefficients are the bilinear transform with prewarping of the
analog Butterworth prototype, K = tan(pi f_c dt):

* order 1: b = (K, K) / (1 + K), a = (1, (K - 1) / (1 + K));
* order 2: b = (K^2, 2 K^2, K^2) / D, a = (1, 2 (K^2 - 1) / D, (1 - sqrt(2) K + K^2) / D),
  D = 1 + sqrt(2) K + K^2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ORDERS", "QParams", "coefficients", "edge", "params", "filtfilt", "apply"]

ORDERS = (1, 2)  # the Butterworth orders offered


class QParams(NamedTuple):
    """Per-run Q filter coefficients (B,) each; a = (1, a1, a2), order 1 has b2 = a2 = 0."""

    on: jax.Array  # (B,) bool: the run has a cutoff (else u_{k+1} passes unfiltered)
    b: tuple  # (b0, b1, b2)
    a: tuple  # (a1, a2)
    zi: tuple  # the filter's steady state per unit input (scipy.signal.lfilter_zi)


def coefficients(order: int, cutoff: np.ndarray, dt: float) -> tuple:
    """(b (B, 3), a (B, 3)) of the digital Butterworth low-pass at ``cutoff`` (B,) [Hz]."""
    K = np.tan(math.pi * np.asarray(cutoff, dtype=np.float64) * dt)
    one, zero = np.ones_like(K), np.zeros_like(K)
    if order == 1:
        b = np.stack([K, K, zero], -1) / (1.0 + K)[:, None]
        a = np.stack([one, (K - 1.0) / (1.0 + K), zero], -1)
    else:
        D = 1.0 + math.sqrt(2.0) * K + K * K
        b = np.stack([K * K, 2.0 * K * K, K * K], -1) / D[:, None]
        a = np.stack([one, 2.0 * (K * K - 1.0) / D, (1.0 - math.sqrt(2.0) * K + K * K) / D], -1)
    return b, a


def _steady_state(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(B, 2) lfilter_zi: the state z with (I - companion(a)^T) z = b[1:] - a[1:] b0."""
    B0 = b[:, 1] - a[:, 1] * b[:, 0]
    B1 = b[:, 2] - a[:, 2] * b[:, 0]
    det = 1.0 + a[:, 1] + a[:, 2]
    return np.stack([(B0 + B1) / det, ((1.0 + a[:, 1]) * B1 - a[:, 2] * B0) / det], -1)


def edge(order: int) -> int:
    """Samples of odd extension at each end (filtfilt's padlen = 3 max(len(a), len(b)))."""
    return 3 * (order + 1)


def params(order: int, cutoff: np.ndarray, dt: float, dtype="float64") -> QParams:
    """The batch's :class:`QParams` for ``cutoff`` (B,) [Hz], NaN where a run has no filter."""
    on = np.isfinite(cutoff)
    b, a = coefficients(order, np.where(on, cutoff, 0.25 / dt), dt)  # a valid filter where off (never applied)
    zi = _steady_state(b, a)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return QParams(on=jnp.asarray(on), b=tuple(f(b[:, i]) for i in range(3)), a=(f(a[:, 1]), f(a[:, 2])),
                   zi=(f(zi[:, 0]), f(zi[:, 1])))


def _lfilter(qp: QParams, x, z):
    """The direct form II transposed recursion over the leading axis of ``x`` from state ``z``."""
    (b0, b1, b2), (a1, a2) = qp.b, qp.a

    def one(z, xj):
        yj = b0 * xj + z[0]
        return (b1 * xj - a1 * yj + z[1], b2 * xj - a2 * yj), yj

    return jax.lax.scan(one, z, x)[1]


def filtfilt(order: int, qp: QParams, x):
    """Zero-phase Q of ``x`` (M, ..., B) along its leading axis (scipy.signal.filtfilt's default)."""
    m = edge(order)
    ext = jnp.concatenate([2.0 * x[:1] - x[m:0:-1], x, 2.0 * x[-1:] - x[-2:-m - 2:-1]])
    y = _lfilter(qp, ext, (qp.zi[0] * ext[0], qp.zi[1] * ext[0]))
    y = _lfilter(qp, y[::-1], (qp.zi[0] * y[-1], qp.zi[1] * y[-1]))[::-1]
    return y[m:-m]


def apply(order: int, qp: QParams, u, N: int) -> tuple:
    """u_{k+1} = Q(u_k + step) on samples 0..N of every run with a cutoff; n arrays (samples, B)."""
    x = jnp.stack([ui[: N + 1] for ui in u], axis=1)  # (N + 1, n, B)
    y = jnp.where(qp.on, filtfilt(order, qp, x), x)
    return tuple(jax.lax.dynamic_update_slice_in_dim(ui, y[:, i], 0, 0) for i, ui in enumerate(u))
