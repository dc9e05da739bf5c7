"""Paper-style figures (Figs. 2-7) from a results directory's arrays.

Every figure reads the plain arrays of ``histories.npz`` (a dict of NumPy arrays,
see :func:`jilc.results.histories`), never the engine, so it works on a loaded run
directory without JAX state. ``h`` may be that dict, an open ``np.load`` file or a
:class:`jilc.results.RunData` (its ``arrays`` are used).

Schema (B runs, K trials at most, n joints, N+1 samples, M saved samples):
``algorithm`` (B,) str, ``gain_set`` (B,) str, ``iterations`` (B,) int (k of the
last trial), ``trials`` (B,) (= iterations + 1), ``converged``/``diverged`` (B,)
bool, ``stop_time`` (B, K) [s], ``cut`` (B, K) bool, ``stop_joint`` (B, K) int
(0-based, -1 if not cut), ``max_abs_error`` (B, K, n), ``error_norm_max`` (B, K),
``eps``/``mu`` (B,), ``T`` (), ``t`` (N+1,), ``q_d`` (N+1, n), ``q`` (B, N+1, n);
optional ``traj`` (B, K, M, n) with ``traj_t`` (M,), and for grid sweeps
``grid_x``/``grid_y`` (B,) with ``grid_x_name``/``grid_y_name`` (0-d str).
Entries past a run's own trials are padding (NaN, or -1 for ``stop_joint``) and
are never drawn.

Each ``plot_*(h, path)`` writes one PNG and returns ``path``, or returns ``None``
when the arrays it needs are absent. :func:`plot_all` writes every figure that
applies to a batch.

The figures are built with the object-oriented API (``matplotlib.figure.Figure``
on an Agg canvas), never through ``pyplot``: nothing needs a display, no global
backend is switched (a notebook's inline backend is left alone), and no figure is
registered in pyplot's figure manager, so none is left open after saving.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PatchCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import MaxNLocator

__all__ = [
    "ALGORITHM_COLORS",
    "plot_final_tracking",
    "plot_error_norm",
    "plot_trajectories",
    "plot_iteration_duration",
    "plot_stop_joints",
    "plot_grid_heatmap",
    "plot_iterations_summary",
    "plot_all",
    "BIG_BATCH",
    "PER_RUN_TRAJECTORIES",
]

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
_MAX_TICKS = 8          # grid heat map: at most this many labelled ticks per axis
_MAX_ANNOTATED = 150    # grid heat map: write k into the cells up to this many cells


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


# ----------------------------------------------------------------------------- figures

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
    B = _batch(h)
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


def plot_stop_joints(h, path):
    """Which joint cut each trial: one row per run, x = iteration, marker = joint.

    Full (uncut) trials are small grey dots, the goal trial of a converged run a
    star; the row label is coloured by algorithm and each row ends with its count
    of cut trials.

    Returns:
      ``path``, or None when ``stop_joint`` or ``cut`` is absent.
    """
    if not _has(h, "stop_joint", "cut"):
        return None
    B = _batch(h)
    sj = np.asarray(_get(h, "stop_joint"), int)
    cut = np.asarray(_get(h, "cut"), bool)
    n = _joint_count(h)
    algos, labels, trials = _algorithms(h), _run_labels(h), _trials(h)
    conv, div = _bools(h, "converged", B), _bools(h, "diverged", B)
    kmax = int(trials.max()) if B else 1

    fig = _new_figure(max(7.0, 3.0 + 0.28 * kmax), 1.6 + 0.45 * B)
    ax = fig.subplots()
    for b in range(B):
        K = trials[b]
        k = np.arange(K)
        full = ~cut[b, :K]
        ax.plot(k[full], np.full(full.sum(), b), ".", color="silver", ms=6)
        for j in range(n):
            sel = cut[b, :K] & (sj[b, :K] == j)
            ax.plot(k[sel], np.full(sel.sum(), b), ls="", marker=_JOINT_MARKERS[j % len(_JOINT_MARKERS)],
                    color=_JOINT_COLORS[j % len(_JOINT_COLORS)], ms=8, mec="black", mew=0.4)
        unknown = cut[b, :K] & ((sj[b, :K] < 0) | (sj[b, :K] >= n))
        ax.plot(k[unknown], np.full(unknown.sum(), b), "x", color="black", ms=7)
        if conv[b] and K > 0:
            ax.plot([K - 1], [b], "*", color="gold", mec="black", mew=0.6, ms=13)
        note = f"{int(cut[b, :K].sum())} cut" + (", diverged" if div[b] else "")
        ax.annotate(note, (1.0, b), xycoords=("axes fraction", "data"), xytext=(4, 0),
                    textcoords="offset points", va="center", fontsize="small")
    ax.set_yticks(range(B), labels)
    for tick, a in zip(ax.get_yticklabels(), algos):
        tick.set_color(_color(a, algos))
    ax.set_ylim(B - 0.5, -0.5)
    ax.set_xlim(-0.7, kmax - 0.3)
    ax.set_xlabel("iteration k")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(True, axis="x", alpha=0.3)
    ax.set_title("Joint that cut each trial")
    handles = [Line2D([], [], ls="", marker=_JOINT_MARKERS[j % len(_JOINT_MARKERS)], ms=8,
                      color=_JOINT_COLORS[j % len(_JOINT_COLORS)], mec="black", mew=0.4,
                      label=f"cut by q{j + 1}") for j in range(n)]
    handles.append(Line2D([], [], ls="", marker=".", color="silver", ms=8, label="full trial"))
    handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="black", mew=0.6, ms=12,
                          label="goal trial"))
    if (cut & ((sj < 0) | (sj >= n))).any():
        handles.append(Line2D([], [], ls="", marker="x", color="black", label="cut (joint unknown)"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize="small")
    return _save(fig, path)


def _grid_cells(h):
    """Place each run on the (grid_y, grid_x) lattice.

    Returns:
      xs (nx,), ys (ny,) sorted unique grid values, and per run its column ``ix``
      (B,) and row ``iy`` (B,) indices.
    """
    xs, ix = np.unique(np.atleast_1d(_get(h, "grid_x")), return_inverse=True)
    ys, iy = np.unique(np.atleast_1d(_get(h, "grid_y")), return_inverse=True)
    return xs, ys, ix.reshape(-1), iy.reshape(-1)


def grid_matrix(h, algorithm: str):
    """One algorithm's ``iterations`` on the (grid_y, grid_x) lattice.

    Args:
      h: histories arrays with ``grid_x``, ``grid_y``, ``iterations``, ``converged``.
      algorithm: e.g. ``"bea"``.
    Returns:
      xs (nx,), ys (ny,), k (ny, nx) float iterations (NaN where no run), and
      state (ny, nx) int: 0 no run, 1 converged, 2 not converged, 3 diverged.
      Two runs of one algorithm on the same cell: the later one is shown.
    """
    B = _batch(h)
    xs, ys, ix, iy = _grid_cells(h)
    sel = np.asarray([a == algorithm for a in _algorithms(h)])
    k = np.full((len(ys), len(xs)), np.nan)
    state = np.zeros((len(ys), len(xs)), int)
    its = np.asarray(_get(h, "iterations"), float).reshape(-1)
    conv, div = _bools(h, "converged", B), _bools(h, "diverged", B)
    k[iy[sel], ix[sel]] = its[sel]
    state[iy[sel], ix[sel]] = np.where(conv[sel], 1, np.where(div[sel], 3, 2))
    return xs, ys, k, state


def _fmt(v) -> str:
    try:
        return f"{float(v):.4g}"
    except (TypeError, ValueError):
        return str(v)


def _ticks(values) -> np.ndarray:
    n = len(values)
    return np.arange(n) if n <= _MAX_TICKS else np.unique(np.linspace(0, n - 1, _MAX_TICKS).round()).astype(int)


def plot_grid_heatmap(h, path):
    """Heat map of ``iterations`` over (grid_x, grid_y), one panel per algorithm.

    Cells are placed by index on the lattice of unique grid values (any spacing,
    e.g. logarithmic, gives square cells; the ticks give the values). Converged
    runs share one colour scale; runs that did not converge are hatched light grey,
    diverged runs hatched red, cells without a run left white.

    Returns:
      ``path``, or None when ``grid_x``/``grid_y`` are absent.
    """
    if not _has(h, "grid_x", "grid_y", "iterations"):
        return None
    algos = _algorithm_order(_algorithms(h))
    xname = _scalar_str(h, "grid_x_name", "grid_x")
    yname = _scalar_str(h, "grid_y_name", "grid_y")
    mats = {a: grid_matrix(h, a) for a in algos}
    conv_k = np.concatenate([m[2][m[3] == 1] for m in mats.values()])
    vmin, vmax = (float(conv_k.min()), float(conv_k.max())) if conv_k.size else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1.0
    norm = Normalize(vmin=vmin, vmax=vmax)
    cmap = "viridis"
    xs, ys = mats[algos[0]][0], mats[algos[0]][1]
    nx, ny = len(xs), len(ys)
    aspect = ny / max(nx, 1)
    width = 4.3 * len(algos) + 1.5
    fig = _new_figure(width, 1.8 + min(8.0, max(2.5, 4.3 * aspect)))
    axes = fig.subplots(1, len(algos), squeeze=False, sharey=True)[0]
    edges_x, edges_y = np.arange(nx + 1) - 0.5, np.arange(ny + 1) - 0.5
    mesh = None
    for ax, a in zip(axes, algos):
        _, _, k, state = mats[a]
        mesh = ax.pcolormesh(edges_x, edges_y, np.ma.masked_where(state != 1, k), cmap=cmap,
                             norm=norm, shading="flat")
        for code, face, hatch in ((2, "#d9d9d9", "///"), (3, "#f2b8b8", "xxx")):
            iy, ix = np.nonzero(state == code)
            if iy.size:
                rects = [Rectangle((x - 0.5, y - 0.5), 1.0, 1.0) for x, y in zip(ix, iy)]
                ax.add_collection(PatchCollection(rects, facecolor=face, edgecolor="#6e6e6e",
                                                  hatch=hatch, linewidth=0.0))
        if nx * ny <= _MAX_ANNOTATED:
            for y, x in zip(*np.nonzero(state == 1)):
                shade = norm(k[y, x])
                ax.text(x, y, f"{int(k[y, x])}", ha="center", va="center", fontsize="x-small",
                        color="white" if shade < 0.6 else "black")
        ax.set_xlim(-0.5, nx - 0.5)
        ax.set_ylim(-0.5, ny - 0.5)
        tx, ty = _ticks(xs), _ticks(ys)
        ax.set_xticks(tx, [_fmt(xs[i]) for i in tx], rotation=45 if nx > 5 else 0)
        ax.set_yticks(ty, [_fmt(ys[i]) for i in ty])
        ax.set_xlabel(xname)
        nrun = int((state > 0).sum())
        ax.set_title(f"{_name(a)}: {int((state == 1).sum())}/{nrun} converged", fontsize="medium")
    axes[0].set_ylabel(yname)
    cb = fig.colorbar(mesh, ax=list(axes), fraction=0.05, pad=0.02)
    cb.set_label("iterations k to the goal\n(hatched: not converged)")
    handles = [Patch(facecolor="#d9d9d9", edgecolor="#6e6e6e", hatch="///", label="not converged"),
               Patch(facecolor="#f2b8b8", edgecolor="#6e6e6e", hatch="xxx", label="diverged")]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize="small")
    fig.suptitle("Iterations to the goal over the grid")
    return _save(fig, path)


def plot_iterations_summary(h, path):
    """Aggregate for big batches: histogram of iterations of converged runs per algorithm.

    Returns:
      ``path``, or None when ``iterations`` is absent.
    """
    if not _has(h, "iterations"):
        return None
    B = _batch(h)
    its = np.asarray(_get(h, "iterations"), int).reshape(-1)
    conv, div = _bools(h, "converged", B), _bools(h, "diverged", B)
    algos = _algorithms(h)
    order = _algorithm_order(algos)
    hi = int(its[conv].max()) if conv.any() else 1
    bins = np.arange(-0.5, hi + 1.5, max(1, math.ceil((hi + 1) / 40)))
    fig = _new_figure(7.5, 4.5)
    ax = fig.subplots()
    for a in order:
        m = np.asarray([x == a for x in algos])
        ok = m & conv
        lab = (f"{_name(a)}: {int(ok.sum())}/{int(m.sum())} converged, "
               f"{int((m & div).sum())} diverged")
        if ok.any():
            lab += f", median k = {np.median(its[ok]):g}"
        ax.hist(its[ok], bins=bins, histtype="step", lw=2.0, color=_color(a, order), label=lab)
    ax.set_xlabel("iterations k to the goal (converged runs)")
    ax.set_ylabel("runs")
    ax.set_title(f"Iterations to the goal, {B} runs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, path)


# ----------------------------------------------------------------------------- all

def plot_all(h, outdir) -> list:
    """Write every figure that applies to ``h`` into ``outdir``; return the written paths.

    Files: ``final_tracking.png`` (Fig. 2), ``error_norm.png`` (Figs. 3, 5, 6),
    ``trajectories_<b>.png`` for every run b when B <= PER_RUN_TRAJECTORIES,
    otherwise ``trajectories.png`` for run 0 only (Fig. 4 left; needs ``traj``),
    ``iteration_duration.png`` (Fig. 4 right, 7), ``stop_joints.png`` and, when
    grid keys are present, ``grid_iterations.png``. For B > BIG_BATCH the per-run
    and per-gain-set figures would be unreadable: only ``grid_iterations.png`` (if
    a grid) and the aggregate ``iterations_summary.png`` are written.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    B = _batch(h)
    jobs = []
    if B <= BIG_BATCH:
        jobs += [(plot_final_tracking, "final_tracking.png", {}),
                 (plot_error_norm, "error_norm.png", {})]
        if B <= PER_RUN_TRAJECTORIES:
            jobs += [(plot_trajectories, f"trajectories_{b}.png", {"run": b}) for b in range(B)]
        else:
            jobs.append((plot_trajectories, "trajectories.png", {"run": 0}))
        jobs += [(plot_iteration_duration, "iteration_duration.png", {}),
                 (plot_stop_joints, "stop_joints.png", {})]
    else:
        jobs.append((plot_iterations_summary, "iterations_summary.png", {}))
    jobs.append((plot_grid_heatmap, "grid_iterations.png", {}))
    written = []
    for fn, name, kw in jobs:
        p = fn(h, outdir / name, **kw)
        if p is not None:
            written.append(Path(p))
    return written
