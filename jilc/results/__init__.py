"""Result files of a run directory, written atomically, and loading them back.

A run directory holds:

* ``histories.npz``: every per-iteration array, the final u and q, the grid, q_d
  (:func:`~jilc.results.run_dir.histories`);
* ``summary.csv``: one row per run (:func:`~jilc.results.rows.table_rows`);
* ``grid.csv`` and figures (PNG) when the app writes them;
* ``summary.json``, written last: ``{"rho", "config", "runs": [...], ...}`` with
  one record per run (:func:`~jilc.results.rows.run_records`).

Layout: :mod:`.atomic` (atomic writes), :mod:`.rows` (the per-run record and its
table row, CSV), :mod:`.run_dir` (writing and loading a run directory).
"""

from .atomic import atomic_write_bytes as atomic_write_bytes
from .atomic import atomic_write_text as atomic_write_text
from .atomic import staged_files as staged_files
from .rows import PAPER_ITERATIONS as PAPER_ITERATIONS
from .rows import run_records as run_records
from .rows import table_rows as table_rows
from .rows import write_csv as write_csv
from .run_dir import SUMMARY as SUMMARY
from .run_dir import RunData as RunData
from .run_dir import find_runs as find_runs
from .run_dir import histories as histories
from .run_dir import load as load
from .run_dir import load_sweep as load_sweep
from .run_dir import save_run as save_run
