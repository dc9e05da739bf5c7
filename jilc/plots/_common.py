"""Shared helpers of the figures: array access, colours and labels, figure creation and saving.

Every ``plot_*`` function of :mod:`jilc.plots` reads the histories arrays through the
accessors here (``h`` may be a dict, an open ``np.load`` file or a
:class:`jilc.results.RunData`), colours runs by algorithm with :data:`ALGORITHM_COLORS`,
and builds its figure with :func:`_new_figure` (a ``Figure`` on an Agg canvas, never
``pyplot``) and writes it with :func:`_save`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 120
# One colour per algorithm, the same in every figure.
ALGORITHM_COLORS = {"bea": "tab:blue", "co": "tab:orange", "ilc": "tab:green"}
_EXTRA_COLORS = ("tab:olive", "tab:cyan", "tab:pink", "tab:gray")
# Joints in the stop-joint figure: colours and markers distinct from the algorithms'.
_JOINT_COLORS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
_JOINT_MARKERS = ("v", "s", "^", "D", "P", "X")
_SET_LINESTYLES = ("-", "--", ":", "-.")
# Above this many runs, per-run figures are unreadable: plot_all writes aggregates only.
BIG_BATCH = 12
# Up to this many runs, plot_all writes one trajectories_<b>.png per run.
PER_RUN_TRAJECTORIES = 6


# ----------------------------------------------------------------------------- access

def _arrays(h) -> Mapping:
    """The mapping of arrays behind ``h`` (dict, NpzFile or RunData)."""
    return getattr(h, "arrays", h)


def _get(h, key):
    """``h[key]`` as an array, or None when absent."""
    h = _arrays(h)
    try:
        if key not in h:
            return None
        return np.asarray(h[key])
    except (KeyError, TypeError):
        return None


def _has(h, *keys) -> bool:
    return all(_get(h, k) is not None for k in keys)


def _strings(h, key, B) -> list:
    a = _get(h, key)
    if a is None:
        return [""] * B
    a = np.atleast_1d(a)
    return [x.decode() if isinstance(x, bytes) else str(x) for x in a.tolist()]


def _scalar_str(h, key, default: str) -> str:
    a = _get(h, key)
    if a is None:
        return default
    x = a.reshape(-1)[0].item() if a.size else default
    return x.decode() if isinstance(x, bytes) else str(x)


def _batch(h) -> int:
    return len(np.atleast_1d(_get(h, "algorithm")))


def _algorithms(h) -> list:
    return [a.lower() for a in _strings(h, "algorithm", _batch(h))]


def _trials(h) -> np.ndarray:
    """Trials of each run, (B,) int: ``trials`` or ``iterations + 1``, within K."""
    tr = _get(h, "trials")
    if tr is None:
        tr = np.asarray(_get(h, "iterations")) + 1
    tr = np.asarray(tr, dtype=int).reshape(-1)
    st = _get(h, "stop_time")
    if st is not None:
        tr = np.minimum(tr, st.shape[1])
    return np.maximum(tr, 0)


def _bools(h, key, B) -> np.ndarray:
    a = _get(h, key)
    return np.zeros(B, bool) if a is None else np.asarray(a, bool).reshape(-1)


def _color(algo: str, order: Sequence[str] = ()) -> str:
    if algo in ALGORITHM_COLORS:
        return ALGORITHM_COLORS[algo]
    others = [a for a in dict.fromkeys(order) if a not in ALGORITHM_COLORS]
    i = others.index(algo) if algo in others else 0
    return _EXTRA_COLORS[i % len(_EXTRA_COLORS)]


def _algorithm_order(algos) -> list:
    """Distinct algorithms, the known ones first in a fixed order (bea, co, ilc)."""
    known = [a for a in ALGORITHM_COLORS if a in algos]
    return known + [a for a in dict.fromkeys(algos) if a not in ALGORITHM_COLORS]


def _name(algo: str) -> str:
    return algo.upper()


def _run_labels(h) -> list:
    """Display label per run, e.g. ``"BEA set1"``; a run index is added to duplicates."""
    B = _batch(h)
    base = [f"{_name(a)} {g}".strip() for a, g in zip(_algorithms(h), _strings(h, "gain_set", B))]
    counts = {lab: base.count(lab) for lab in base}
    return [f"{lab} #{b}" if counts[lab] > 1 else lab for b, lab in enumerate(base)]


def _gain_sets(h) -> dict:
    """Gain set -> run indices, in order of first appearance."""
    groups: dict = {}
    for b, g in enumerate(_strings(h, "gain_set", _batch(h))):
        groups.setdefault(g, []).append(b)
    return groups


def _finite(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.where(np.isfinite(x), x, np.nan)


def _positive(x) -> np.ndarray:
    """For log axes: non-finite and non-positive values become gaps."""
    x = _finite(x)
    return np.where(x > 0, x, np.nan)


def _status(converged: bool, diverged: bool, k: int) -> str:
    if converged:
        return f"k = {k}"
    return "diverged" if diverged else "not converged"


def _panel_grid(count: int, max_cols: int = 3):
    ncols = max(1, min(max_cols, count))
    return ncols, max(1, math.ceil(count / ncols))


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    fig.clear()  # release the artists now; the figure was never registered with pyplot
    return path


def _unique_legend(fig: Figure, axes, extra=(), **kwargs) -> None:
    """One figure legend from the labelled artists of all ``axes`` (first of each label)."""
    handles: dict = {}
    for ax in axes:
        for hnd, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, hnd)
    for hnd in extra:
        handles.setdefault(hnd.get_label(), hnd)
    if handles:
        fig.legend(list(handles.values()), list(handles.keys()), **kwargs)


def _joint_count(h) -> int:
    for key in ("q_d", "max_abs_error", "q"):
        a = _get(h, key)
        if a is not None:
            return int(a.shape[-1])
    return 3


# ----------------------------------------------------------------------------- per-trial error norms

def _per_trial(values) -> np.ndarray:
    """A run's recorded values per trial (None where a trial has none: NaN, a gap in the line)."""
    return np.array([np.nan if x is None else x for x in values])


def _label_trial_grid(axes, legend_size: float) -> None:
    """A grid of max_j ||e(t_j)||-per-trial panels: trial on the bottom row, the norm on the
    left column, the legend in the first panel."""
    for ax in axes[-1]:
        ax.set_xlabel("trial k")
    for ax in axes[:, 0]:
        ax.set_ylabel("max ||e(t_j)|| [rad]")
    axes[0, 0].legend(fontsize=legend_size)
