"""How the step-wise API estimates y' and y'' from measured positions.

A lab's robot measures positions (encoders) and their time stamps; the learning law
(3.2) also reads y' and y''. Where the sensor gives them (an exact simulator), they
are used as measured; otherwise a derivative estimator maps (t, y) to (y', y'').
An estimator is any function ``(t (m,), y (m, n)) -> (y' (m, n), y'' (m, n))``:
the default is :func:`central_differences`; a filtered estimator (a noisy sensor's)
plugs in through ``jilc.stepwise.init(..., derivatives=...)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["central_differences"]


def central_differences(t: np.ndarray, y: np.ndarray) -> tuple:
    """(y', y''): second-order central differences on the (possibly non-uniform) time
    stamps ``t``, one-sided of second order at the ends (``numpy.gradient``,
    ``edge_order=2``); y'' is the difference of y'. Needs at least 3 samples.

    Args:
      t: (m,) time stamps [s], strictly increasing.
      y: (m, n) positions at them.

    Returns:
      (y' (m, n), y'' (m, n)).
    """
    yd = np.gradient(y, t, axis=0, edge_order=2)
    return yd, np.gradient(yd, t, axis=0, edge_order=2)
