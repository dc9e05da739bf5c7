"""Diagnostic figures beyond the paper: stop joints, grid heat map, iterations summary.

Each ``plot_*(h, path)`` writes one PNG and returns ``path``, or returns ``None`` when
the arrays it needs are absent.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from ._common import (
    _JOINT_COLORS,
    _JOINT_MARKERS,
    _algorithm_order,
    _algorithms,
    _batch,
    _bools,
    _color,
    _get,
    _has,
    _joint_count,
    _name,
    _new_figure,
    _run_labels,
    _save,
    _scalar_str,
    _strings,
    _trials,
)

__all__ = [
    "plot_stop_joints",
    "grid_matrix",
    "plot_grid_heatmap",
    "plot_iterations_summary",
    "plot_excursions",
]

_MAX_TICKS = 8          # grid heat map: at most this many labelled ticks per axis
_MAX_ANNOTATED = 150    # grid heat map: write k into the cells up to this many cells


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


def plot_excursions(h, path):
    """Worst excursion of each run outside the eps-hypercylinder and the CO box over all
    its trials (histories arrays of a run directory): how far and how long. Returns
    None without the excursion arrays."""
    if not _has(h, "cylinder_excess", "box_excess"):
        return None
    labels = [f"{a} {g}" for a, g in zip(_strings(h, "algorithm", _batch(h)), _strings(h, "gain_set", _batch(h)))]
    fig = _new_figure(max(6.0, 0.6 * len(labels) + 2), 5.0)
    for k, (region, title) in enumerate((("cylinder", "outside ||e|| < eps"), ("box", "outside the CO box"))):
        ax = fig.add_subplot(2, 1, k + 1)
        excess = np.nan_to_num(np.asarray(_get(h, f"{region}_excess"), dtype=float), nan=0.0).max(axis=1)
        time = np.nan_to_num(np.asarray(_get(h, f"{region}_time"), dtype=float), nan=0.0).max(axis=1)
        x = np.arange(len(labels))
        ax.bar(x - 0.2, excess, 0.4, label="how far [rad]")
        ax2 = ax.twinx()
        ax2.bar(x + 0.2, time, 0.4, color="tab:red", alpha=0.6, label="how long [s]")
        ax.set_xticks(x, labels, rotation=30, fontsize=7)
        ax.set_ylabel("how far [rad]")
        ax2.set_ylabel("how long [s]")
        ax.set_title(f"worst excursion {title}")
    return _save(fig, path)
