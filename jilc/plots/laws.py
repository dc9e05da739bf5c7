"""The laws preset's figure (docs/laws.md#the-comparison): max_j ||e(t_j)|| per trial of
BEA, CO and plain ILC for one gain set, one panel per law, from docs/results/laws.json
(``jilc.results.laws.record``); the encoder's noise as line style."""

from __future__ import annotations

import numpy as np

from ._common import _new_figure, _save

__all__ = ["laws_figure"]

COLOURS = {"bea": "tab:blue", "co": "tab:orange", "ilc": "tab:green"}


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
        e = np.array([np.nan if x is None else x for x in r["error_norm"]])
        ax.semilogy(np.arange(len(e)), e, color=COLOURS[r["algorithm"]], lw=1.0,
                    ls="-" if r["sigma"] == sigmas[0] else "--",
                    label=f"{r['algorithm'].upper()}, sigma {r['sigma']:g}")
        ax.set_title(r["law"], fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("trial k")
    for ax in axes[:, 0]:
        ax.set_ylabel("max ||e(t_j)|| [rad]")
    axes[0, 0].legend(fontsize=5)
    return _save(fig, path)
