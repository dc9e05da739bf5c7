"""Feedback and learning gains: the :class:`Gains` pytree, the paper's sets, batching.

The paper's gain sets (3.8), (3.11) and (3.12) are defined here and nowhere else:
the Hydra config (``jilc.app.schema``) takes its defaults from :data:`PAPER_GAINS`.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

__all__ = ["Gains", "PAPER_GAINS", "GAIN_FIELDS", "paper_gains", "stack_gains", "gain_matrices"]


class Gains(NamedTuple):
    """Feedback (3.1) and learning (3.2) gains.

    Each field is (n,) (a diagonal), (n, n), or with a leading batch axis (B, n, n)
    (or (B, n) diagonals when B != n).

    Attributes:
      Kp: position feedback gain of (3.1) [1/s^2].
      Kv: velocity feedback gain of (3.1) [1/s].
      Lp: position learning gain of (3.2) [1/s^2].
      Lv: velocity learning gain of (3.2) [1/s].
    """

    Kp: np.ndarray  # position feedback [1/s^2]
    Kv: np.ndarray  # velocity feedback [1/s]
    Lp: np.ndarray  # position learning [1/s^2]
    Lv: np.ndarray  # velocity learning [1/s]


GAIN_FIELDS = Gains._fields

# The paper's gain sets, as diagonals (docs/model.md#8-the-papers-reported-results).
PAPER_GAINS = {
    "set1": dict(Kp=(120.0,) * 3, Kv=(60.0,) * 3, Lp=(100.0,) * 3, Lv=(20.0,) * 3),  # (3.8)
    "set2": dict(Kp=(150.0,) * 3, Kv=(80.0,) * 3, Lp=(70.0,) * 3, Lv=(15.0,) * 3),  # (3.11)
    "set3": dict(  # (3.12)
        Kp=(100.0, 120.0, 130.0), Kv=(20.0, 40.0, 60.0), Lp=(65.0, 70.0, 80.0), Lv=(15.0, 20.0, 45.0)
    ),
}


def paper_gains(name: str) -> Gains:
    """The paper's gain set "set1" (3.8), "set2" (3.11) or "set3" (3.12), as (3, 3) matrices.

    Args:
      name: "set1", "set2" or "set3".

    Returns:
      :class:`Gains` of (3, 3) diagonal matrices.

    Raises:
      ValueError: an unknown name (the message names ``gain_set``).
    """
    if name not in PAPER_GAINS:
        raise ValueError(f"gain_set: unknown name {name!r}; expected one of {sorted(PAPER_GAINS)}")
    return Gains(**{k: np.diag(np.asarray(v)) for k, v in PAPER_GAINS[name].items()})


def stack_gains(gains: Sequence[Gains], n: int | None = None) -> Gains:
    """Stack gain sets into one batched :class:`Gains` of (B, n, n) matrices.

    Args:
      gains: the gain sets, one per run (or each already batched); every field
        (n,), (n, n), (B_i, n) or (B_i, n, n).
      n: the number of joints; default that of the first set's ``Kp``.

    Returns:
      :class:`Gains` whose fields are (B, n, n), B the total number of runs.
    """
    gains = list(gains)
    if not gains:
        raise ValueError("stack_gains: need at least one gain set")
    if n is None:
        n = np.shape(gains[0].Kp)[-1]
    mats = [gain_matrices(g, n) for g in gains]
    return Gains(*[np.concatenate([m[f] for m in mats]) for f in range(4)])


def _gain_matrix(value, n: int, name: str) -> np.ndarray:
    """(n,), (n, n), (B, n) or (B, n, n) -> (B, n, n) float64 (B = 1 if unbatched)."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 1 and a.shape == (n,):
        return np.diag(a)[None]
    if a.ndim == 2 and a.shape == (n, n):
        return a[None]
    if a.ndim == 2 and a.shape[1] == n:
        return np.stack([np.diag(row) for row in a])
    if a.ndim == 3 and a.shape[1:] == (n, n):
        return a
    raise ValueError(
        f"gains.{name}: expected shape (n,), (n, n), (B, n) or (B, n, n) with n={n}, got {a.shape}"
    )


def gain_matrices(gains: Gains, n: int) -> list:
    """The four fields of ``gains`` as (B, n, n) float64 arrays (B = 1 if unbatched)."""
    return [_gain_matrix(getattr(gains, f), n, f) for f in GAIN_FIELDS]
