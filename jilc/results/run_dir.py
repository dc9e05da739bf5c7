"""A run directory: histories.npz, summary.csv, summary.json (written last), and loading it back."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from ..model.paper_signals import desired as paper_desired
from .atomic import atomic_write_bytes, atomic_write_text
from .rows import run_records, table_rows, write_csv

__all__ = ["SUMMARY", "histories", "save_run", "RunData", "load", "find_runs", "load_sweep"]

SUMMARY = "summary.json"  # written last: its presence marks a complete run directory


def histories(result, gain_sets, *, reference: Callable = paper_desired, extra: dict | None = None,
              signals: bool = True) -> dict:
    """The arrays of ``histories.npz`` (the schema :mod:`jilc.plots` reads).

    ``q_d`` is ``reference`` (the run's own desired trajectory, a function of time
    returning (q_d, q'_d, q''_d)) on the sample grid ``t``. ``signals`` False leaves
    out each run's last feed-forward ``u`` and positions ``q`` (B, N+1, n): a big
    batch's bulk, which its figures do not read.
    """
    with jax.enable_x64(True):  # the reference in float64, like the run itself
        q_d = np.asarray(reference(result.t)[0], dtype=np.float64)
    h = dict(
        algorithm=np.asarray(result.algorithm), gain_set=np.asarray(gain_sets),
        iterations=result.iterations, trials=result.trials,
        converged=result.converged, diverged=result.diverged,
        stop_time=result.stop_time, cut=result.cut, stop_joint=result.stop_joint,
        max_abs_error=result.max_abs_error, error_norm_max=result.error_norm_max,
        eps=result.eps, mu=result.mu, disturbance_scale=result.disturbance_scale,
        q_min=result.q_min, q_max=result.q_max,
        T=np.asarray(result.t[-1]), t=result.t, q_d=q_d,
        Kp=result.gains.Kp, Kv=result.gains.Kv, Lp=result.gains.Lp, Lv=result.gains.Lv,
        placement=np.asarray(result.placement), **result.excursion,
    )
    if signals:
        h["q"], h["u"] = result.q, result.u
    if result.traj is not None:
        h["traj"], h["traj_t"] = result.traj, result.traj_t
    h.update(extra or {})
    return h


def save_run(outdir, result, gain_sets=None, *, rho: float, config: dict, reference: Callable = paper_desired,
             extra_arrays: dict | None = None, extra_summary: dict | None = None,
             extra_files: Callable | None = None, signals: bool = True) -> dict:
    """Write histories.npz, summary.csv and, last, summary.json (each atomically).

    Args:
      outdir: the run directory.
      result: the :class:`~jilc.IlcResult`.
      gain_sets: (B,) label of each run's gains (default: see :func:`run_records`).
      rho: the convergence factor of (2.4), NaN if not computed.
      config: the resolved config, stored in summary.json.
      reference: the run's desired trajectory (stored as ``q_d``).
      extra_arrays: more arrays for histories.npz (e.g. the grid's axes).
      extra_summary: more entries for summary.json.
      extra_files: ``f(outdir, arrays, records)`` writing more files (grid.csv,
        figures) before summary.json, so that summary.json still comes last.
      signals: write each run's last u and q (see :func:`histories`).

    Returns:
      The summary dict.
    """
    outdir = Path(outdir)
    records = run_records(result, gain_sets)
    labels = [r["gain_set"] for r in records]
    arrays = histories(result, labels, reference=reference, extra=extra_arrays, signals=signals)
    summary = {"rho": float(rho), "config": config, "runs": records,
               "wall_time_s": float(result.wall_time), "dt": float(result.dt),
               "substeps": int(result.substeps)}
    summary.update(extra_summary or {})
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(outdir / "histories.npz", buf.getvalue())
    write_csv(outdir / "summary.csv", table_rows(records))
    if extra_files is not None:
        extra_files(outdir, arrays, records)
    atomic_write_text(outdir / SUMMARY, json.dumps(summary, indent=1))
    return summary


@dataclass(frozen=True)
class RunData:
    """A run directory loaded back (:func:`load`).

    Attributes:
      path: the run directory.
      summary: the dict of its ``summary.json``.
      arrays: the arrays of its ``histories.npz``, by name.
    """

    path: Path
    summary: dict
    arrays: dict

    @property
    def runs(self) -> list:
        """The per-run records (:func:`~jilc.results.rows.run_records`)."""
        return self.summary["runs"]

    def table(self) -> list:
        """One flat row per run, the columns of summary.csv."""
        return table_rows(self.runs)

    def __getitem__(self, key: str) -> Any:
        return self.arrays[key]


def load(run_dir) -> RunData:
    """Load a run directory written by ``python -m jilc`` (or :func:`save_run`).

    Args:
      run_dir: the directory, holding ``summary.json`` and ``histories.npz``.

    Returns:
      :class:`RunData`.

    Raises:
      FileNotFoundError: no ``summary.json`` (not a finished jilc run).
    """
    run_dir = Path(run_dir)
    summary_path = run_dir / SUMMARY
    if not summary_path.is_file():
        raise FileNotFoundError(f"run_dir: no {SUMMARY} in {run_dir} (not a finished jilc run)")
    summary = json.loads(summary_path.read_text())
    with np.load(run_dir / "histories.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return RunData(path=run_dir, summary=summary, arrays=arrays)


def find_runs(root) -> list:
    """Run directories (holding summary.json) under ``root``, sorted."""
    return sorted(p.parent for p in Path(root).rglob(SUMMARY))


def load_sweep(sweep_dir) -> list:
    """Every finished run directory of a multirun directory, as :class:`RunData`.

    Args:
      sweep_dir: the multirun directory (``multirun/DATE/TIME``).

    Returns:
      A list of :class:`RunData`, one per directory under it that holds a
      ``summary.json``, sorted by path.
    """
    return [load(d) for d in find_runs(sweep_dir)]
