"""Figures of a calibration: the distribution of scores, and each count's sensitivity
to each unknown. They read the arrays of ``calibration.npz`` (a dict of NumPy arrays)."""

from __future__ import annotations

import numpy as np

from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from ._common import _new_figure, _save

__all__ = ["plot_score_distribution", "plot_sensitivity", "plot_counts", "plot_pairs", "plot_ladder"]

RUN_LABELS = ("BEA 1", "CO 1", "BEA 2", "CO 2", "BEA 3", "CO 3")


def plot_score_distribution(c, path):
    """Histogram of the iteration distance, one bar stack per number of claims held."""
    distance, claims = np.asarray(c["distance"]), np.asarray(c["claims"])
    scored = claims.shape[-1]
    claims = claims.sum(axis=-1)
    fig = _new_figure(7.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    bins = np.arange(0, max(int(distance.max()) + 2, 2))
    held = sorted(set(claims.tolist()))
    ax.hist([distance[claims == h] for h in held], bins=bins, stacked=True,
            label=[f"{h} of {scored} claims" for h in held])
    best = int(distance.min())
    ax.axvline(best, color="k", lw=0.8, ls="--")
    ax.set_xlabel("sum over the six runs of |iterations - paper's|")
    ax.set_ylabel("variants")
    ax.set_title(f"{distance.size} variants; best distance {best}")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_sensitivity(c, path):
    """The six iteration counts of a search's variants against each unknown that varies
    (:func:`plot_counts` on the columns of ``calibration.npz``)."""
    screen = dict(reached=np.asarray(c["reached_rho"], bool), iterations=np.asarray(c["iterations"]))
    for k in ("radius", "co_margin", "scale"):
        screen[k] = np.asarray(c[k], float)
    for name in ("mass", "com", "inertia"):
        for j in (1, 2, 3):
            if f"{name}_error_{j}" in c:
                screen[f"{name}_{j}"] = np.asarray(c[f"{name}_error_{j}"], float)
    return plot_counts({"search": screen}, path, "search", paper=tuple(np.asarray(c["paper_iterations"]).tolist()))


# ----------------------------------------------------------------------------- the ladder

LOG_COLUMNS = ("radius", "mass_1", "mass_2", "mass_3", "com_1", "com_2", "com_3", "inertia_1", "inertia_2",
               "inertia_3")  # factors and the radius: log axes
LINEAR_COLUMNS = ("co_margin", "scale")
GOAL = 2  # the band around the paper's counts


def free_columns(screen: dict) -> list:
    """The unknowns that vary among a family's variants (fixed ones get no panel)."""
    return [k for k in LOG_COLUMNS + LINEAR_COLUMNS
            if k in screen and np.ptp(np.asarray(screen[k], float)) > 1e-9 * max(1.0, np.abs(screen[k]).max())]


def _bands(x, y, log: bool, bins: int = 6):
    """Bin centres, the 10/50/90 % quantiles of y in quantile bins of x, and the bins' edges."""
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    which = np.clip(np.digitize(x, edges[1:-1]), 0, edges.size - 2)
    mid = np.sqrt(edges[1:] * edges[:-1]) if log else 0.5 * (edges[1:] + edges[:-1])
    q = np.array([np.quantile(y[which == b], (0.1, 0.5, 0.9)) if np.any(which == b) else (np.nan,) * 3
                  for b in range(mid.size)])
    return mid, q, edges


def plot_counts(screens: dict, path, family: str, paper=(19, 13, 20, 16, 13, 9)):
    """The six iteration counts of one family's screen against each free unknown: the
    variants as points, the 10-90 % quantile band and median per quantile bin of the
    unknown, the paper's count (line) and its +-2 band; factors and radius on log axes."""
    s = screens[family]
    ok = np.asarray(s["reached"], bool)
    its = np.asarray(s["iterations"], float)[ok]
    cols = free_columns({k: np.asarray(v)[ok] if k in LOG_COLUMNS + LINEAR_COLUMNS else v for k, v in s.items()})
    rows = max(len(cols), 1)
    if not cols:  # a discrete family: the counts against its variants
        fig = _new_figure(7.0, 3.5)
        ax = fig.add_subplot(1, 1, 1)
        for k in range(6):
            ax.plot(np.full(len(its), k), its[:, k], "k.", alpha=0.5)
            ax.plot([k - 0.3, k + 0.3], [paper[k]] * 2, color="tab:green")
        ax.set_xticks(range(6))
        ax.set_xticklabels(RUN_LABELS)
        ax.set_ylabel("iterations")
        ax.set_title(f"{family}: no unknown varies; the counts of its {len(its)} variants (green: the paper's)", fontsize=9)
        return _save(fig, path)
    fig = _new_figure(2.3 * 6, 1.9 * rows)
    for r, name in enumerate(cols):
        x = np.asarray(s[name], float)[ok]
        log = name in LOG_COLUMNS
        for k in range(6):
            ax = fig.add_subplot(rows, 6, r * 6 + k + 1)
            y = its[:, k]
            ax.axhspan(paper[k] - GOAL, paper[k] + GOAL, color="tab:green", alpha=0.15, lw=0)
            ax.axhline(paper[k], color="tab:green", lw=0.8)
            ax.scatter(x, y, s=3, alpha=0.35, color="k", lw=0)
            if x.size >= 20:
                mid, q, edges = _bands(x, y, log)
                for b in range(mid.size):  # each quantile bin its own box: no line across bins
                    ax.fill_between(edges[b:b + 2], q[b, 0], q[b, 2], color="tab:blue", alpha=0.25, lw=0)
                ax.plot(mid, q[:, 1], "_", color="tab:blue", ms=8, mew=1.5)
            if log:
                ax.set_xscale("log")
                narrow = x.max() < 4 * x.min()  # under a factor 4: ticks evenly spaced in value
                ax.xaxis.set_major_locator(MaxNLocator(4) if narrow else LogLocator(subs=(1.0, 2.0, 5.0)))
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_ylim(0, min(float(its.max()) + 2, 42))
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(RUN_LABELS[k], fontsize=8)
            if k == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(f"{family}: iterations against each free unknown ({int(ok.sum())} variants; green: the paper's "
                 f"count +-{GOAL}; blue: per quantile bin of the unknown, its 10-90 % band and median)", fontsize=9)
    return _save(fig, path)


def plot_pairs(screens: dict, path, family: str | None = None):
    """Pairwise scatter of the free unknowns of one family's variants that meet the goal
    at the screen's step (counts within +-2, claims 1-6; where none does, claims 1-6 but
    5), over all its variants (grey): how well the data pin the unknowns."""
    name = family or max(screens, key=lambda f: len(free_columns(screens[f])))
    s = screens[name]
    cols = free_columns(s)
    m = len(cols) - 1  # rows: cols[1:], columns: cols[:-1]
    fig = _new_figure(1.7 * m + 1, 1.7 * m + 1)
    goal, label = goal_mask(s), "claims 1-6"
    if not goal.any():
        goal, label = goal_mask(s, skip=(4,)), "claims 1-4 and 6 (none holds 5)"
    near = (np.asarray(s["distance"]) <= np.quantile(s["distance"], 0.05)) & ~goal
    for i, a in enumerate(cols[1:]):
        for j, b in enumerate(cols[: i + 1]):
            ax = fig.add_subplot(m, m, i * m + j + 1)
            x, y = np.asarray(s[b], float), np.asarray(s[a], float)
            ax.scatter(x, y, s=2, color="0.8", lw=0)
            ax.scatter(x[near], y[near], s=4, color="tab:blue", lw=0)
            ax.scatter(x[goal], y[goal], s=8, color="tab:red", lw=0)
            if b in LOG_COLUMNS:
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())
            if a in LOG_COLUMNS:
                ax.set_yscale("log")
                ax.yaxis.set_minor_formatter(NullFormatter())
            ax.tick_params(labelsize=5)
            if j == 0:
                ax.set_ylabel(a, fontsize=7)
            if i == m - 1:
                ax.set_xlabel(b, fontsize=7)
    fig.suptitle(f"{name}: the {int(goal.sum())} variants with counts within +-{GOAL} and {label} at the screen's "
                 f"step (red), the best 5 % by distance (blue), all {len(goal)} (grey)", fontsize=9)
    return _save(fig, path)


def goal_mask(s: dict, paper=(19, 13, 20, 16, 13, 9), skip=()) -> np.ndarray:
    """(V,) bool: counts within +-GOAL of ``paper`` and every claim of ``s["claims"]`` but ``skip`` held."""
    its, claims = np.asarray(s["iterations"]), np.asarray(s["claims"], bool)
    keep = [k for k in range(claims.shape[1]) if k not in skip]
    return (np.asarray(s["reached"], bool) & (np.abs(its - np.asarray(paper)).max(axis=-1) <= GOAL)
            & claims[:, keep].all(axis=-1))


def plot_ladder(summary: dict, path):
    """Per family (free unknowns on x): the best variant's distance at the screen's step
    and at the fine step, and the claims it holds at the fine step."""
    fams = summary["families"]
    fig = _new_figure(8.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(fams))
    coarse = [f["best"]["coarse"]["distance"] for f in fams]
    fine = [f["best"]["fine"]["distance"] for f in fams]
    ax.plot(x, coarse, "o", color="tab:blue", label="distance at the screen's step")
    ax.plot(x, fine, "s", color="tab:red", label="distance at the fine step")
    for k, f in enumerate(fams):
        claims = [v for v in f["best"]["fine"]["claims"].values() if v is not None]
        ax.annotate(f"{sum(claims)}/{len(claims)}", (x[k], fine[k]), textcoords="offset points", xytext=(6, 4), fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{f['name']}\n({f['free']} free)" for f in fams], fontsize=7)
    ax.set_ylabel("sum |iterations - paper's| of the best")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("The parsimony ladder (labels: claims held / evaluated at the fine step)", fontsize=9)
    return _save(fig, path)
