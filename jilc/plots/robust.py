"""The robust preset's figure (docs/robust.md): max_j ||e(t_j)|| per trial of BEA, CO
and ILC for one gain set under each condition of ``arm.cross``, from summary.json."""

from __future__ import annotations

import numpy as np

from ._common import ALGORITHM_COLORS, _label_trial_grid, _new_figure, _per_trial, _save

__all__ = ["robust_figure"]


def robust_figure(summary: dict, path, gain_set: str = "set1"):
    """A grid of panels (noise x disturbance, limit as line style) for ``gain_set``; saved to ``path``."""
    runs = [r for r in summary["runs"] if r["gain_set"].split()[0] == gain_set]
    cond = [dict(p.split("=", 1) for p in r["gain_set"].split()[1:]) for r in runs]
    sigmas = list(dict.fromkeys(c["sensor_sigma"] for c in cond))
    dists = list(dict.fromkeys(c["disturbance"] for c in cond))
    fig = _new_figure(3.2 * len(sigmas), 2.6 * len(dists))
    axes = fig.subplots(len(dists), len(sigmas), sharex=True, sharey=True, squeeze=False)
    for r, c in zip(runs, cond):
        ax = axes[dists.index(c["disturbance"]), sigmas.index(c["sensor_sigma"])]
        e = _per_trial(r["max_error_norm"])
        ax.semilogy(np.arange(len(e)), e, color=ALGORITHM_COLORS.get(r["algorithm"], "k"),
                    ls="-" if c["torque_limit"] == "none" else "--", lw=1.0,
                    label=f"{r['algorithm'].upper()} limit {c['torque_limit']}")
        ax.set_title(f"sigma {c['sensor_sigma']} rad, disturbance {c['disturbance']}", fontsize=8)
    _label_trial_grid(axes, 6)
    return _save(fig, path)
