"""Result files of a run directory, written atomically, and loading them back.

A run directory holds:

* ``summary.json``: ``{"rho", "config", "runs": [...], ...}``, one entry per run
  with plain values (see :func:`summary_runs`);
* ``summary.csv``: one row per run;
* ``histories.npz``: every per-iteration array, the final u and q, the grid;
* figures (PNG), written by :mod:`jilc.plots`.

Every file is written to a temporary name in the same directory and renamed, so a
killed job leaves complete files or none.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .model.reference import desired

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "save_run",
    "summary_runs",
    "RunData",
    "load",
    "load_sweep",
    "PAPER_ITERATIONS",
]

# SPEC section 5: the paper's iteration counts, (gain set, algorithm) -> k.
PAPER_ITERATIONS = {
    ("set1", "bea"): 19, ("set1", "co"): 13,
    ("set2", "bea"): 20, ("set2", "co"): 16,
    ("set3", "bea"): 13, ("set3", "co"): 9,
}

CSV_FIELDS = [
    "run", "algorithm", "gain_set", "converged", "diverged", "iterations", "paper_iterations",
    "cut_trials", "final_e1", "final_e2", "final_e3", "eps", "mu", "disturbance_scale",
]


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _float(x):
    x = float(x)
    return x if np.isfinite(x) else None


def summary_runs(result, gain_sets) -> list:
    """One plain-values dict per run of an :class:`~jilc.ilc.IlcResult`."""
    runs = []
    for b in range(result.batch):
        K = int(result.trials[b])
        joints = result.stop_joint[b, :K]
        runs.append({
            "algorithm": result.algorithm[b],
            "gain_set": gain_sets[b],
            "gains": {f: np.asarray(getattr(result.gains, f)[b]).tolist() for f in result.gains._fields},
            "converged": bool(result.converged[b]),
            "diverged": bool(result.diverged[b]),
            "iterations": int(result.iterations[b]),
            "paper_iterations": PAPER_ITERATIONS.get((gain_sets[b], result.algorithm[b])),
            "cut_trials": int(result.cut[b, :K].sum()),
            "stop_times": [_float(x) for x in result.stop_time[b, :K]],
            "stop_joints": [int(j) if j >= 0 else None for j in joints],
            "max_error_norm": [_float(x) for x in result.error_norm_max[b, :K]],
            "final_max_abs_error": [_float(x) for x in result.final_max_abs_error[b]],
            "eps": float(result.eps[b]),
            "mu": float(result.mu[b]),
            "disturbance_scale": float(result.disturbance_scale[b]),
        })
    return runs


def _csv_text(runs: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    for i, r in enumerate(runs):
        e = r["final_max_abs_error"] + [None] * 3
        w.writerow({
            "run": i, "algorithm": r["algorithm"], "gain_set": r["gain_set"],
            "converged": r["converged"], "diverged": r["diverged"], "iterations": r["iterations"],
            "paper_iterations": "" if r["paper_iterations"] is None else r["paper_iterations"],
            "cut_trials": r["cut_trials"], "final_e1": e[0], "final_e2": e[1], "final_e3": e[2],
            "eps": r["eps"], "mu": r["mu"], "disturbance_scale": r["disturbance_scale"],
        })
    return buf.getvalue()


def histories(result, gain_sets, extra: dict | None = None) -> dict:
    """The arrays of ``histories.npz`` (the schema :mod:`jilc.plots` reads)."""
    h = dict(
        algorithm=np.asarray(result.algorithm), gain_set=np.asarray(gain_sets),
        iterations=result.iterations, trials=result.trials,
        converged=result.converged, diverged=result.diverged,
        stop_time=result.stop_time, cut=result.cut, stop_joint=result.stop_joint,
        max_abs_error=result.max_abs_error, error_norm_max=result.error_norm_max,
        eps=result.eps, mu=result.mu, disturbance_scale=result.disturbance_scale,
        q_min=result.q_min, q_max=result.q_max,
        T=np.asarray(result.t[-1]), t=result.t, q_d=np.asarray(desired(result.t)[0]),
        q=result.q, u=result.u,
        Kp=result.gains.Kp, Kv=result.gains.Kv, Lp=result.gains.Lp, Lv=result.gains.Lv,
    )
    if result.traj is not None:
        h["traj"], h["traj_t"] = result.traj, result.traj_t
    h.update(extra or {})
    return h


def save_run(outdir, result, gain_sets, *, rho: float, config: dict, extra_arrays=None,
             extra_summary=None) -> dict:
    """Write summary.json, summary.csv and histories.npz (each atomically).

    Returns the summary dict.
    """
    outdir = Path(outdir)
    runs = summary_runs(result, list(gain_sets))
    summary = {"rho": float(rho), "config": config, "runs": runs,
               "wall_time_s": float(result.wall_time), "dt": float(result.dt),
               "substeps": int(result.substeps)}
    summary.update(extra_summary or {})
    buf = io.BytesIO()
    np.savez_compressed(buf, **histories(result, list(gain_sets), extra_arrays))
    atomic_write_bytes(outdir / "histories.npz", buf.getvalue())
    atomic_write_text(outdir / "summary.csv", _csv_text(runs))
    # summary.json last: its presence marks a complete run directory.
    atomic_write_text(outdir / "summary.json", json.dumps(summary, indent=1))
    return summary


@dataclass(frozen=True)
class RunData:
    """A run directory loaded back: ``summary`` (dict) and ``arrays`` (dict of arrays)."""

    path: Path
    summary: dict
    arrays: dict

    @property
    def runs(self) -> list:
        return self.summary["runs"]

    def table(self) -> list:
        """One row per run: algorithm, gain set, iterations (and the paper's), cut trials, errors."""
        return [
            {
                "run": i, "algorithm": r["algorithm"], "gain_set": r["gain_set"],
                "converged": r["converged"], "iterations": r["iterations"],
                "paper_iterations": r.get("paper_iterations"), "cut_trials": r["cut_trials"],
                "final_max_abs_error": r["final_max_abs_error"],
            }
            for i, r in enumerate(self.runs)
        ]

    def __getitem__(self, key: str) -> Any:
        return self.arrays[key]


def load(run_dir) -> RunData:
    """Load a run directory written by ``python -m jilc`` (or :func:`save_run`)."""
    run_dir = Path(run_dir)
    summary_path = run_dir / "summary.json"
    if not summary_path.is_file():
        raise FileNotFoundError(f"run_dir: no summary.json in {run_dir} (not a finished jilc run)")
    summary = json.loads(summary_path.read_text())
    with np.load(run_dir / "histories.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return RunData(path=run_dir, summary=summary, arrays=arrays)


def find_runs(root) -> list:
    """Run directories (holding summary.json) under ``root``, sorted."""
    root = Path(root)
    return sorted(p.parent for p in root.rglob("summary.json"))


def load_sweep(sweep_dir) -> list:
    """Every finished run directory of a multirun directory, as :class:`RunData`."""
    return [load(d) for d in find_runs(sweep_dir)]
