"""What a job prints: the comparison table, the grid summary and the progress bar."""

from __future__ import annotations

import sys

from ..results.rows import table_rows

__all__ = ["Progress", "format_table", "format_grid_summary"]


class Progress:
    """A one-line progress bar over ILC iterations on stderr (run_ilc's ``progress`` callback)."""

    def __init__(self, total_iterations: int, stream=None, width: int = 24):
        self.total = total_iterations
        self.stream = stream or sys.stderr
        self.width = width

    def __call__(self, k, info):
        done = int(self.width * (k + 1) / self.total)
        bar = "#" * done + "-" * (self.width - done)
        self.stream.write(
            f"\r[{bar}] iteration {k + 1}/{self.total}  runs finished {info['finished']}/{info['total']}"
            f"  worst max||e|| {info['worst_error']:.3g}   "
        )
        if info["finished"] == info["total"] or k + 1 == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _status(row: dict) -> str:
    return "yes" if row["converged"] else ("DIV" if row["diverged"] else "no")


def format_table(records: list) -> str:
    """The comparison table of per-run records: iterations (the paper's), cut trials, final errors."""
    rows = table_rows(records)
    head = (f"{'run':>3}  {'algorithm':<9} {'gain set':<22} {'conv':<5} {'iters':>5} {'paper':>5} "
            f"{'cuts':>5}   final max |e_i|")
    lines = [head, "-" * len(head)]
    for row in rows:
        errs = ", ".join("nan" if v is None else f"{v:.2e}" for k, v in row.items() if k.startswith("final_e"))
        paper = "-" if row["paper_iterations"] is None else row["paper_iterations"]
        lines.append(f"{row['run']:>3}  {row['algorithm']:<9} {row['gain_set']:<22} {_status(row):<5} "
                     f"{row['iterations']:>5} {paper:>5} {row['cut_trials']:>5}   ({errs})")
    return "\n".join(lines)


def format_grid_summary(records: list) -> str:
    """Per algorithm: how many grid points converged, and the fewest iterations."""
    rows, lines = table_rows(records), []
    for a in sorted({r["algorithm"] for r in rows}):
        sel = [r for r in rows if r["algorithm"] == a]
        conv = [r["iterations"] for r in sel if r["converged"]]
        lines.append(f"{a}: {len(conv)}/{len(sel)} grid points converged; "
                     f"fewest iterations {min(conv) if conv else None}")
    return "\n".join(lines)
