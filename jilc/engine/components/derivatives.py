"""q' and q'' from a trial's measured positions (the learning update's rates, an
encoder sensor's :mod:`.sensor`), along the sample axis, non-causal.

* ``central``: central differences, (y_{j+1} - y_{j-1}) / 2 dt and
  (y_{j+1} - 2 y_j + y_{j-1}) / dt^2, at the ends the quadratic through the first
  (last) three samples: the Savitzky-Golay fit of window 3 and degree 2;
* ``savgol``: the Savitzky-Golay fit (least-squares polynomial of degree p over a
  window of w samples), its derivative at the window's centre; the first and last
  w // 2 samples take the derivative of the fit over the first (last) window
  (scipy.signal.savgol_filter's ``mode="interp"``);
* ``lowpass``: the zero-phase Butterworth of :mod:`.q_filter` (per-run cutoff) on y,
  then central differences.

The coefficients are NumPy constants of (w, p, dt): the fit is a convolution with
fixed weights, written out as w shifted slices.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from . import q_filter

__all__ = ["savgol_weights", "savgol", "savgol_inner", "savgol_ends", "fit", "prefilter", "rates"]


def savgol_weights(window: int, polyorder: int, deriv: int, dt: float, at=None) -> np.ndarray:
    """Weights c (len(at), window): the ``deriv``-th derivative at offsets ``at`` (from the
    window's centre, in samples; default 0) of the least-squares polynomial of degree
    ``polyorder`` through ``window`` samples is c @ y_window / dt^deriv."""
    half = window // 2
    x = np.arange(window, dtype=np.float64) - half
    A = np.vander(x, polyorder + 1, increasing=True)  # columns x^0 .. x^p
    coef = np.linalg.pinv(A)  # (p + 1, window): polynomial coefficients from the samples
    at = np.zeros(1) if at is None else np.asarray(at, dtype=np.float64)
    powers = np.arange(polyorder + 1)
    fall = np.array([math.factorial(k) / math.factorial(k - deriv) if k >= deriv else 0.0 for k in powers])
    basis = fall[None, :] * np.where(powers[None, :] >= deriv,
                                     at[:, None] ** np.maximum(powers[None, :] - deriv, 0), 0.0)
    return basis @ coef / dt ** deriv


def savgol_inner(y, window: int, polyorder: int, deriv: int, dt: float):
    """The Savitzky-Golay derivative of ``y`` (L, ...) along axis 0 at the centres of its
    L - window + 1 full windows (samples window // 2 .. L - window // 2 - 1)."""
    M = y.shape[0]
    c = savgol_weights(window, polyorder, deriv, dt)[0]
    return sum(float(c[k]) * y[k: M - window + 1 + k] for k in range(window))


def savgol_ends(y, window: int, polyorder: int, deriv: int, dt: float) -> tuple:
    """(head, tail): the derivative at the first and last window // 2 samples of ``y``
    (M, ...), from the fit over its first (last) window (``mode="interp"``)."""
    M, half = y.shape[0], window // 2
    head_w = savgol_weights(window, polyorder, deriv, dt, np.arange(half) - half)  # (half, window)
    tail_w = savgol_weights(window, polyorder, deriv, dt, np.arange(1, half + 1))
    return (jnp.tensordot(jnp.asarray(head_w, y.dtype), y[:window], axes=1),
            jnp.tensordot(jnp.asarray(tail_w, y.dtype), y[M - window:], axes=1))


def savgol(y, window: int, polyorder: int, deriv: int, dt: float):
    """The Savitzky-Golay derivative of ``y`` (M, ...) along axis 0 (``mode="interp"``)."""
    head, tail = savgol_ends(y, window, polyorder, deriv, dt)
    return jnp.concatenate([head, savgol_inner(y, window, polyorder, deriv, dt), tail])


def fit(kind) -> tuple:
    """(window, polyorder) of the sensor's derivative: its Savitzky-Golay fit, or the
    quadratic through three samples (central differences, also after the low-pass)."""
    return (kind.window, kind.polyorder) if kind.derivative == "savgol" else (3, 2)


def prefilter(kind, p, y):
    """``y`` (M, n, B) as the derivative filter fits it: low-passed (zero phase) for
    ``lowpass``, as measured otherwise."""
    return q_filter.filtfilt(2, p.lowpass, y) if kind.derivative == "lowpass" else y


def rates(kind, p, y, dt: float) -> tuple:
    """(y', y'') of the measured samples ``y`` (M, n, B) by the sensor's ``derivative``."""
    y = prefilter(kind, p, y)
    window, order = fit(kind)
    return savgol(y, window, order, 1, dt), savgol(y, window, order, 2, dt)
