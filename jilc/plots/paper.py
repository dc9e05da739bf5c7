"""The figures that reproduce the paper: Figs. 2-7 (tracking, error norm, trajectories, durations).

Each ``plot_*(h, path)`` writes one PNG and returns ``path``, or returns ``None`` when
the arrays it needs are absent.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ._common import (
    _SET_LINESTYLES,
    _algorithms,
    _batch,
    _bools,
    _color,
    _finite,
    _gain_sets,
    _get,
    _has,
    _name,
    _new_figure,
    _panel_grid,
    _positive,
    _run_labels,
    _save,
    _status,
    _strings,
    _trials,
    _unique_legend,
)

__all__ = [
    "plot_final_tracking",
    "plot_error_norm",
    "plot_trajectories",
    "plot_iteration_duration",
]


def plot_final_tracking(h, path, runs: Sequence[int] | None = None):
    """Fig. 2: desired q_d(t) and each selected run's last-trial q(t), one subplot per joint.

    Args:
      h: histories arrays; uses ``t`` (N+1,), ``q_d`` (N+1, n), ``q`` (B, N+1, n).
      path: PNG to write.
      runs: run indices to draw (default: all runs).
    Returns:
      ``path``, or None when ``t``, ``q_d`` or ``q`` is absent.
    """
    if not _has(h, "t", "q_d", "q"):
        return None
    t, q_d, q = _get(h, "t"), _get(h, "q_d"), _get(h, "q")
    B, n = q.shape[0], q_d.shape[-1]
    runs = list(range(B)) if runs is None else [int(r) for r in runs]
    algos, labels = _algorithms(h), _run_labels(h)
    sets = list(_gain_sets(h))
    gs = _strings(h, "gain_set", B)
    conv, div, its = _bools(h, "converged", B), _bools(h, "diverged", B), _trials(h) - 1

    fig = _new_figure(9.0, 1.0 + 2.4 * n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        ax.plot(t, q_d[:, j], color="black", lw=3.0, alpha=0.35, label=r"$q_d$ (desired)", zorder=1)
        for b in runs:
            ls = _SET_LINESTYLES[sets.index(gs[b]) % len(_SET_LINESTYLES)]
            lab = f"{labels[b]} ({_status(conv[b], div[b], its[b])})"
            ax.plot(t, _finite(q[b, :, j]), color=_color(algos[b], algos), ls=ls, lw=1.3,
                    label=lab, zorder=2)
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("Final trajectory tracking (last trial of each run)")
    _unique_legend(fig, axes[:1], loc="outside lower center", ncols=min(4, len(runs) + 1),
                   fontsize="small")
    return _save(fig, path)


def plot_error_norm(h, path):
    """Figs. 3, 5, 6: maximum error norm per iteration, one panel per gain set (log scale).

    Per run a thick line with markers gives max_t ||e||_2 (``error_norm_max``) and a
    thin dashed line max_{i,t} |e_i| (max over joints of ``max_abs_error``), the
    quantity that the goal bound mu applies to. eps is drawn dashed, mu dotted.
    Cut trials are drawn as hollow markers.

    Returns:
      ``path``, or None when ``error_norm_max`` is absent.
    """
    if not _has(h, "error_norm_max"):
        return None
    B = _batch(h)
    en = _positive(_get(h, "error_norm_max"))
    mae = _get(h, "max_abs_error")
    emax = None if mae is None else _positive(np.nanmax(np.where(np.isfinite(mae), mae, -np.inf),
                                                        axis=-1))
    cut = _get(h, "cut")
    cut = np.zeros(en.shape, bool) if cut is None else np.asarray(cut, bool)
    eps, mu = _get(h, "eps"), _get(h, "mu")
    algos, labels, trials = _algorithms(h), _run_labels(h), _trials(h)
    conv, div = _bools(h, "converged", B), _bools(h, "diverged", B)
    groups = _gain_sets(h)

    ncols, nrows = _panel_grid(len(groups))
    fig = _new_figure(5.0 * ncols, 1.3 + 3.6 * nrows)
    axes = fig.subplots(nrows, ncols, sharey=True, squeeze=False).ravel()
    for ax, (gset, members) in zip(axes, groups.items()):
        same_set_label = len({algos[b] for b in members}) == len(members)
        notes = []
        for b in members:
            K = trials[b]
            k = np.arange(K)
            c = _color(algos[b], algos)
            who = _name(algos[b]) if same_set_label else labels[b]
            y = en[b, :K]
            ax.semilogy(k, y, color=c, lw=1.8, label=rf"{who}: $\max_t\,\|e\|_2$", zorder=3)
            full, cutk = ~cut[b, :K], cut[b, :K]
            ax.plot(k[full], y[full], "o", color=c, ms=4.5, zorder=4)
            ax.plot(k[cutk], y[cutk], "o", mfc="white", mec=c, mew=1.3, ms=5, zorder=4)
            if emax is not None:
                ax.semilogy(k, emax[b, :K], color=c, lw=0.9, ls="--", marker=".", ms=3,
                            alpha=0.85, label=rf"{who}: $\max_{{i,t}}\,|e_i|$", zorder=2)
            notes.append(f"{who}: {_status(conv[b], div[b], K - 1)}")
        for vals, ls, sym in ((eps, "--", r"\varepsilon"), (mu, ":", r"\mu")):
            if vals is None:
                continue
            vals = np.atleast_1d(vals).reshape(-1)
            for v in np.unique(_finite(vals[members])):
                if np.isfinite(v) and v > 0:
                    ax.axhline(v, color="dimgray", ls=ls, lw=1.2, label=rf"${sym} = {v:g}$")
        ax.set_title(f"Maximum error norm – {gset}\n" + ", ".join(notes), fontsize="medium")
        ax.set_xlabel("iteration k")
        ax.grid(True, which="both", alpha=0.25)
        ax.xaxis.get_major_locator().set_params(integer=True)
    for ax in axes[len(groups):]:
        ax.set_visible(False)
    for ax in axes[::ncols]:
        ax.set_ylabel("error [rad]")
    hollow = Line2D([], [], ls="", marker="o", mfc="white", mec="black", label="cut trial (hollow)")
    _unique_legend(fig, axes[:len(groups)], extra=[hollow] if cut.any() else [],
                   loc="outside lower center", ncols=4, fontsize="small")
    return _save(fig, path)


def plot_trajectories(h, path, run: int = 0):
    """Fig. 4 left: one run's trajectories through the iterations, coloured by iteration.

    A cut trial is drawn up to its stop time T_k (``stop_time``, when present).

    Args:
      h: histories arrays; uses ``traj`` (B, K, M, n), ``traj_t`` (M,), and
        ``t``/``q_d`` for the desired trajectory.
      run: the run to draw.
    Returns:
      ``path``, or None when ``traj``/``traj_t`` are absent.
    """
    if not _has(h, "traj", "traj_t"):
        return None
    traj, tt = _get(h, "traj"), _get(h, "traj_t")
    B, K, _, n = traj.shape
    if not -B <= run < B:
        raise IndexError(f"run {run} out of range for a batch of {B}")
    run %= B
    trials = min(int(_trials(h)[run]), K) if _has(h, "iterations") or _has(h, "trials") else K
    kept = [k for k in range(trials) if np.isfinite(traj[run, k]).any()]
    cmap = "viridis"
    norm = Normalize(vmin=0, vmax=max(1, kept[-1] if kept else 1))
    sm = ScalarMappable(norm=norm, cmap=cmap)

    fig = _new_figure(9.0, 1.0 + 2.4 * n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    # A cut trial is drawn up to its stop time T_k: past it the engine freezes the
    # state, and the flat tails would hide the learning.
    st = _get(h, "stop_time")
    shown = {k: tt <= (st[run, k] + 1e-9 if st is not None and np.isfinite(st[run, k]) else np.inf)
             for k in kept}
    for j, ax in enumerate(axes):
        for k in kept:
            ax.plot(tt[shown[k]], traj[run, k, shown[k], j], color=sm.to_rgba(k), lw=1.0, alpha=0.9)
        if _has(h, "t", "q_d"):
            ax.plot(_get(h, "t"), _get(h, "q_d")[:, j], color="black", lw=2.5,
                    label=r"$q_d$ (desired)", zorder=5)
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    status = _status(_bools(h, "converged", B)[run], _bools(h, "diverged", B)[run], trials - 1)
    axes[0].set_title(f"Trajectory tracking through iterations – {_run_labels(h)[run]} ({status})")
    if _has(h, "t", "q_d"):
        axes[0].legend(loc="best", fontsize="small")
    cb = fig.colorbar(sm, ax=list(axes), fraction=0.04, pad=0.01)
    cb.set_label("iteration k")
    cb.locator = MaxNLocator(integer=True)
    cb.update_ticks()
    return _save(fig, path)


def plot_iteration_duration(h, path):
    """Fig. 4 right, Fig. 7: trial duration T_k per iteration, one panel per gain set.

    Returns:
      ``path``, or None when ``stop_time`` is absent.
    """
    if not _has(h, "stop_time"):
        return None
    st = _finite(_get(h, "stop_time"))
    cut = _get(h, "cut")
    cut = np.zeros(st.shape, bool) if cut is None else np.asarray(cut, bool)
    T = _get(h, "T")
    T = float(T.reshape(-1)[0]) if T is not None else float(np.nanmax(st))
    algos, labels, trials = _algorithms(h), _run_labels(h), _trials(h)
    groups = _gain_sets(h)

    ncols, nrows = _panel_grid(len(groups))
    fig = _new_figure(5.0 * ncols, 1.0 + 3.3 * nrows)
    axes = fig.subplots(nrows, ncols, sharey=True, squeeze=False).ravel()
    for ax, (gset, members) in zip(axes, groups.items()):
        same_set_label = len({algos[b] for b in members}) == len(members)
        for b in members:
            K = trials[b]
            k = np.arange(K)
            c = _color(algos[b], algos)
            who = _name(algos[b]) if same_set_label else labels[b]
            ncut = int(cut[b, :K].sum())
            ax.plot(k, st[b, :K], color=c, lw=1.5, marker="o", ms=4,
                    label=f"{who} ({ncut} cut / {K} trials)")
        ax.axhline(T, color="dimgray", ls="--", lw=1.0, label=f"T = {T:.3g} s")
        ax.set_title(f"Iteration duration time – {gset}", fontsize="medium")
        ax.set_xlabel("iteration k")
        ax.set_ylim(0.0, 1.08 * T)
        ax.grid(True, alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.legend(loc="best", fontsize="small")
    for ax in axes[len(groups):]:
        ax.set_visible(False)
    for ax in axes[::ncols]:
        ax.set_ylabel(r"$T_k$ [s]")
    return _save(fig, path)
