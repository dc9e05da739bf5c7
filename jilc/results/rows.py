"""One row per run: the per-run record, its flat table row, and CSV files of such rows.

:func:`run_records` builds the record of every run of an :class:`~jilc.IlcResult`
(the entries of summary.json's ``"runs"``); :func:`table_rows` flattens records to
the columns of every table jilc writes or prints (summary.csv, grid.csv,
sweep_summary.csv, the console table, ``IlcResult.table()``); :func:`write_csv`
writes rows atomically. The number of joints comes from the records, never from a
constant.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..engine.gains import PAPER_GAINS, paper_gains
from .atomic import atomic_write_text

__all__ = ["PAPER_ITERATIONS", "paper_gain_set", "run_records", "table_rows", "write_csv"]

# The paper's iteration counts, (gain set, algorithm) -> k (docs/model.md#8-the-papers-reported-results).
PAPER_ITERATIONS = {
    ("set1", "bea"): 19, ("set1", "co"): 13,
    ("set2", "bea"): 20, ("set2", "co"): 16,
    ("set3", "bea"): 13, ("set3", "co"): 9,
}
CUSTOM = "custom"  # the label of gains that are none of the paper's sets


def _float(x):
    """A finite float, or None (JSON has no NaN)."""
    x = float(x)
    return x if np.isfinite(x) else None


def paper_gain_set(gains, b: int) -> str:
    """The name of the paper's gain set equal to run b's gains, else ``"custom"``."""
    mats = [np.asarray(getattr(gains, f)[b]) for f in gains._fields]
    for name in PAPER_GAINS:
        if all(m.shape == p.shape and np.array_equal(m, p) for m, p in zip(mats, paper_gains(name))):
            return name
    return CUSTOM


def run_records(result, gain_sets=None) -> list:
    """One record of plain values per run of ``result`` (summary.json's ``"runs"``).

    Args:
      result: an :class:`~jilc.IlcResult` of B runs.
      gain_sets: (B,) label of each run's gains; default: the paper's set the gains
        equal (``"set1"`` ...), else ``"custom"``.

    Returns:
      B dicts: algorithm, gain_set, gains, converged, diverged, iterations,
      paper_iterations, cut_trials, stop_times, stop_joints, max_error_norm,
      final_max_abs_error (n), eps, mu, disturbance_scale, disturbance_placement,
      saturated_time (per trial, when the result has it), and the worst excursions over all trials outside the eps-hypercylinder and the
      CO box (``cylinder_excursion``, ``box_excursion``: how far [rad], how long [s],
      which joint (0-based, None if never outside), in which trial). Non-finite
      numbers are None.
    """
    worst = {region: result.worst_excursion(region) for region in ("cylinder", "box")}
    labels = [paper_gain_set(result.gains, b) for b in range(result.batch)] if gain_sets is None \
        else list(gain_sets)
    runs = []
    for b in range(result.batch):
        K = int(result.trials[b])
        runs.append({
            "algorithm": result.algorithm[b],
            "gain_set": labels[b],
            "gains": {f: np.asarray(getattr(result.gains, f)[b]).tolist() for f in result.gains._fields},
            "converged": bool(result.converged[b]),
            "diverged": bool(result.diverged[b]),
            "iterations": int(result.iterations[b]),
            "paper_iterations": PAPER_ITERATIONS.get((labels[b], result.algorithm[b])),
            "cut_trials": int(result.cut[b, :K].sum()),
            "stop_times": [_float(x) for x in result.stop_time[b, :K]],
            "stop_joints": [int(j) if j >= 0 else None for j in result.stop_joint[b, :K]],
            "max_error_norm": [_float(x) for x in result.error_norm_max[b, :K]],
            "final_max_abs_error": [_float(x) for x in result.final_max_abs_error[b]],
            "eps": float(result.eps[b]),
            "mu": float(result.mu[b]),
            "disturbance_scale": float(result.disturbance_scale[b]),
            "disturbance_placement": result.placement[b],
            # per trial, the time [s] some joint's command was beyond its limit (docs/robust.md)
            **({} if result.saturated_time is None else
               {"saturated_time": [_float(x) for x in result.saturated_time[b, :K]]}),
            # per trial, the norm-optimal update's conjugate gradients' relative residual (docs/laws.md)
            **({} if getattr(result, "cg_residual", None) is None else
               {"cg_residual": [_float(x) for x in result.cg_residual[b, :K]]}),
            **{f"{region}_excursion": {
                "excess": float(w["excess"][b]), "time": float(w["time"][b]),
                "joint": int(w["joint"][b]) if w["joint"][b] >= 0 else None,
                "trial": int(w["trial"][b]) if w["trial"][b] >= 0 else None} for region, w in worst.items()},
        })
    return runs


def table_rows(records) -> list:
    """Records -> flat rows: run, algorithm, gain_set, converged, diverged, iterations,
    paper_iterations, cut_trials, final_e1 .. final_e{n}, eps, mu, disturbance_scale,
    then {cylinder,box}_{excess,time,joint} (joints 1-based, empty if never outside)."""
    rows = []
    for i, r in enumerate(records):
        row = {"run": i}
        row.update({k: r.get(k) for k in ("algorithm", "gain_set", "converged", "diverged", "iterations",
                                         "paper_iterations", "cut_trials")})
        row.update({f"final_e{j + 1}": e for j, e in enumerate(r["final_max_abs_error"])})
        row.update({k: r.get(k) for k in ("eps", "mu", "disturbance_scale")})
        for region in ("cylinder", "box"):
            ex = r.get(f"{region}_excursion")
            if ex is not None:
                row.update({f"{region}_excess": ex["excess"], f"{region}_time": ex["time"],
                            f"{region}_joint": None if ex["joint"] is None else ex["joint"] + 1})
        rows.append(row)
    return rows


def write_csv(path, rows) -> Path:
    """Write ``rows`` (dicts) as CSV, atomically: the columns are every key, in first-seen
    order; a missing or None value is an empty cell."""
    fields = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, restval="")
    w.writeheader()
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())
