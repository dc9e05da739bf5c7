"""The laws preset's figure (docs/laws.md#the-comparison): max_j ||e(t_j)|| per trial of
BEA, CO and plain ILC for one gain set, one panel per law, from docs/results/laws.json
(``jilc.results.laws.record``); the encoder's noise as line style."""

from __future__ import annotations

import numpy as np

from ._common import ALGORITHM_COLORS, _label_trial_grid, _new_figure, _per_trial, _save

__all__ = ["laws_figure"]


def laws_figure(rec: dict, path, gain_set: str = "set1"):
    """A grid of panels, one per law, for ``gain_set``; saved to ``path``."""
    runs = [r for r in rec["runs"] if r["gain_set"] == gain_set]
    laws = list(dict.fromkeys(r["law"] for r in runs))
    sigmas = sorted({r["sigma"] for r in runs})
    cols = 5
    rows = -(-len(laws) // cols)
    fig = _new_figure(2.6 * cols, 2.3 * rows)
    axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)
    for r in runs:
        ax = axes.flat[laws.index(r["law"])]
        e = _per_trial(r["error_norm"])
        ax.semilogy(np.arange(len(e)), e, color=ALGORITHM_COLORS[r["algorithm"]], lw=1.0,
                    ls="-" if r["sigma"] == sigmas[0] else "--",
                    label=f"{r['algorithm'].upper()}, sigma {r['sigma']:g}")
        ax.set_title(r["law"], fontsize=8)
    _label_trial_grid(axes, 5)
    return _save(fig, path)
