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
Layout: :mod:`jilc.plots._common` (array access, colours, labels, figure
creation/saving), :mod:`jilc.plots.paper` (Figs. 2-7), :mod:`jilc.plots.diagnostics`
(stop joints, grid heat map, iterations summary); this module chooses which figures
apply to a batch (:func:`plot_all`) and re-exports the public names.
"""

from __future__ import annotations

from pathlib import Path

# Shared helpers and constants (the private ones stay importable from jilc.plots as before).
from ._common import (  # noqa: F401
    _EXTRA_COLORS,
    _JOINT_COLORS,
    _JOINT_MARKERS,
    _SET_LINESTYLES,
    ALGORITHM_COLORS,
    BIG_BATCH,
    DPI,
    PER_RUN_TRAJECTORIES,
    _algorithm_order,
    _algorithms,
    _arrays,
    _batch,
    _bools,
    _color,
    _finite,
    _gain_sets,
    _get,
    _has,
    _joint_count,
    _name,
    _new_figure,
    _panel_grid,
    _positive,
    _run_labels,
    _save,
    _scalar_str,
    _status,
    _strings,
    _trials,
    _unique_legend,
)
from .diagnostics import (  # noqa: F401
    grid_matrix,
    plot_grid_heatmap,
    plot_excursions,
    plot_iterations_summary,
    plot_stop_joints,
)
from .paper import (
    plot_error_norm,
    plot_final_tracking,
    plot_iteration_duration,
    plot_trajectories,
)

__all__ = [
    "ALGORITHM_COLORS",
    "plot_final_tracking",
    "plot_error_norm",
    "plot_trajectories",
    "plot_iteration_duration",
    "plot_stop_joints",
    "plot_grid_heatmap",
    "plot_iterations_summary",
    "plot_excursions",
    "plot_all",
    "BIG_BATCH",
    "PER_RUN_TRAJECTORIES",
]


def plot_all(h, outdir) -> list:
    """Write every figure that applies to ``h`` into ``outdir``; return the written paths.

    Files: ``final_tracking.png`` (Fig. 2), ``error_norm.png`` (Figs. 3, 5, 6),
    ``trajectories_<b>.png`` for every run b when B <= PER_RUN_TRAJECTORIES,
    otherwise ``trajectories.png`` for run 0 only (Fig. 4 left; needs ``traj``),
    ``iteration_duration.png`` (Fig. 4 right, 7), ``stop_joints.png``,
    ``excursions.png`` (the worst excursions outside the safe regions) and, when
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
                 (plot_stop_joints, "stop_joints.png", {}),
                 (plot_excursions, "excursions.png", {})]
    else:
        jobs.append((plot_iterations_summary, "iterations_summary.png", {}))
    jobs.append((plot_grid_heatmap, "grid_iterations.png", {}))
    written = []
    for fn, name, kw in jobs:
        p = fn(h, outdir / name, **kw)
        if p is not None:
            written.append(Path(p))
    return written
