"""``python -m jilc.report DIR``: rebuild the comparison table and figures from disk.

DIR is a run directory (holding summary.json) or a multirun directory (whose jobs
hold one each). Nothing is recomputed: the table comes from summary.json, the
figures from histories.npz; a multirun also gets its sweep_summary.csv rebuilt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .console import format_table
from .sweep import aggregate_sweep
from ..results import find_runs, load, staged_files


def report(path, *, figures: bool = True, out=None) -> list:
    """Print the table of every run directory under ``path``; rewrite its figures."""
    path = Path(path)
    runs = find_runs(path)
    if not runs:
        raise FileNotFoundError(f"DIR: no summary.json under {path} (not a jilc run or multirun)")
    for run_dir in runs:
        data = load(run_dir)
        label = run_dir.relative_to(path) if run_dir != path else run_dir
        print(f"== {label}  (rho = {data.summary.get('rho', float('nan')):.4f})")
        print(format_table(data.runs))
        if figures:
            from ..plots import plot_all

            target = Path(out) / str(run_dir.relative_to(path)) if out else run_dir
            with staged_files(target) as stage:  # each figure replaced complete, by a rename
                written = plot_all(dict(data.arrays), stage)
            print(f"figures: {', '.join(Path(p).name for p in written)}")
    if len(runs) > 1 or runs[0] != path:
        csv_path = aggregate_sweep(path)
        print(f"sweep summary: {csv_path}")
    return runs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jilc.report", description=__doc__.splitlines()[0])
    parser.add_argument("dir", help="a run or multirun directory")
    parser.add_argument("--no-figures", action="store_true", help="only print the tables")
    parser.add_argument("--out", default=None, help="write figures here instead of into DIR")
    args = parser.parse_args(argv)
    try:
        report(args.dir, figures=not args.no_figures, out=args.out)
    except FileNotFoundError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
