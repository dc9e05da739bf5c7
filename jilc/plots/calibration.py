"""Figures of a calibration: the distribution of scores, and each count's sensitivity
to each unknown. They read the arrays of ``calibration.npz`` (a dict of NumPy arrays)."""

from __future__ import annotations

import numpy as np

from ._common import _new_figure, _save

__all__ = ["plot_score_distribution", "plot_sensitivity"]

RUN_LABELS = ("BEA 1", "CO 1", "BEA 2", "CO 2", "BEA 3", "CO 3")


def plot_score_distribution(c, path):
    """Histogram of the iteration distance, one bar stack per number of claims held."""
    distance, claims = np.asarray(c["distance"]), np.asarray(c["claims"]).sum(axis=-1)
    fig = _new_figure(7.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    bins = np.arange(0, max(int(distance.max()) + 2, 2))
    held = sorted(set(claims.tolist()))
    ax.hist([distance[claims == h] for h in held], bins=bins, stacked=True,
            label=[f"{h} of 5 claims" for h in held])
    best = int(distance.min())
    ax.axvline(best, color="k", lw=0.8, ls="--")
    ax.set_xlabel("sum over the six runs of |iterations - paper's|")
    ax.set_ylabel("variants")
    ax.set_title(f"{distance.size} variants; best distance {best}")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_sensitivity(c, path, columns=None):
    """For each unknown (a column of the variants), the six iteration counts against
    its value: binned medians, the paper's count as a dashed line."""
    columns = columns or [k for k in ("radius", "mass_error_1", "mass_error_2", "mass_error_3",
                                      "inertia_error_3", "com_error_3", "co_margin", "scale", "rho") if k in c]
    its = np.asarray(c["iterations"])
    paper = np.asarray(c["paper_iterations"])
    cols = 3
    rows = -(-len(columns) // cols)
    fig = _new_figure(4.0 * cols, 3.0 * rows)
    for k, name in enumerate(columns):
        ax = fig.add_subplot(rows, cols, k + 1)
        x = np.asarray(c[name], dtype=float)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 9)))
        if edges.size < 2:
            ax.set_title(f"{name} (fixed)")
            continue
        mid = 0.5 * (edges[1:] + edges[:-1])
        which = np.clip(np.digitize(x, edges[1:-1]), 0, edges.size - 2)
        for r in range(its.shape[1]):
            med = [np.median(its[which == b, r]) if np.any(which == b) else np.nan for b in range(mid.size)]
            line, = ax.plot(mid, med, marker="o", ms=3, lw=1, label=RUN_LABELS[r])
            ax.axhline(paper[r], color=line.get_color(), lw=0.6, ls="--")
        ax.set_xlabel(name)
        ax.set_ylabel("iterations (median)")
    fig.axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("Sensitivity of the iteration counts to each unknown (dashed: the paper's)")
    return _save(fig, path)
