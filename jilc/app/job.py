"""One job: a config -> run_ilc -> a complete run directory (checkpointed, resumable)."""

from __future__ import annotations

import logging
from pathlib import Path

from ..engine import distributed
from ..engine.loop import run_ilc
from ..results.atomic import staged_files
from ..results.rows import table_rows, write_csv
from ..results.run_dir import SUMMARY, load, save_run
from . import checkpoint as ckpt
from .console import Progress, format_grid_summary, format_table
from .errors import ConfigError, config_error
from .experiment import Experiment, build_experiment
from .schema import typed_config

__all__ = ["MAX_TRAJECTORY_RUNS", "run_job", "grid_rows"]

log = logging.getLogger("jilc")

MAX_TRAJECTORY_RUNS = 64  # larger batches keep only the last trial's positions (no Fig. 4 per run)


def grid_rows(arrays: dict, records: list) -> list:
    """grid.csv: the two grid gains of each run, then its table row."""
    xn, yn = str(arrays["grid_x_name"]), str(arrays["grid_y_name"])
    return [{xn: float(x), yn: float(y), **row}
            for x, y, row in zip(arrays["grid_x"], arrays["grid_y"], table_rows(records))]


def _extra_files(exp: Experiment, figures: bool):
    """grid.csv and the figures, written before summary.json (see save_run)."""
    def write(outdir: Path, arrays: dict, records: list) -> None:
        if exp.grid is not None:
            write_csv(outdir / "grid.csv", grid_rows(arrays, records))
        if figures:
            from ..plots import plot_all

            with staged_files(outdir) as stage:  # each PNG appears complete, by a rename
                plot_all(arrays, stage)
    return write


def _agreed(flag: bool, key: str) -> bool:
    """Process 0's ``flag`` on every process of a multi-process run (the others must
    see the run directory too, on a shared file system, to read what it decided)."""
    value = distributed.broadcast_text("1" if flag else "0", key) == "1"
    if value != flag:
        raise ConfigError(f"resume: process {distributed.process_index()} does not see the run directory as "
                          "process 0 does; a multi-process resume needs it on a file system every process shares")
    return value


def run_job(cfg: dict, outdir) -> dict | None:
    """Run one job from a config dict into ``outdir``; returns the summary.

    After every ``output.checkpoint_every`` iterations the loop state (u_k and the
    histories) is saved atomically to ``checkpoint.npz``. With ``resume=true`` a job
    whose results are complete is skipped, and an interrupted one continues from its
    checkpoint. summary.json is written last; the checkpoint is removed after it.

    In a multi-process run (:mod:`jilc.engine.distributed`) every process runs the
    engine, and only process 0 writes, prints and returns the summary (the others
    return None).
    """
    from ..model.contraction import contraction_factor

    outdir = Path(outdir)
    cfg = typed_config(cfg)
    exp = build_experiment(cfg)
    out = cfg["output"]
    writer = distributed.is_writer()
    if _agreed(cfg["resume"] and (outdir / SUMMARY).is_file(), "complete"):
        if not writer:
            return None
        print(f"complete, skipped: {outdir}")
        return load(outdir).summary
    numbers = {k: v for k, v in cfg.items() if k != "distributed"}  # how many processes changes no number
    fp, path = ckpt.fingerprint(numbers), outdir / ckpt.CHECKPOINT
    state = ckpt.load(path, fp) if _agreed(cfg["resume"] and path.is_file(), "checkpoint") else None
    if state is not None:
        log.info("resuming %s at iteration %d", outdir, int(state["next_k"]))
    every = out["trajectory_every"] if exp.batch <= MAX_TRAJECTORY_RUNS else 0
    save_every = out["checkpoint_every"]

    def checkpoint(s: dict) -> None:  # called in every process (the state is gathered); process 0 saves
        if writer and save_every > 0 and int(s["next_k"]) % save_every == 0:
            ckpt.save(path, s, fp)

    log.info("running %d runs (%s) at dt=%g, substeps=%d", exp.batch, ", ".join(sorted(set(exp.algorithms))),
             exp.kwargs["dt"], exp.kwargs["substeps"])
    if writer:
        outdir.mkdir(parents=True, exist_ok=True)
    try:
        result = run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms), save_trajectories=every,
                         progress=Progress(exp.kwargs["max_iterations"]) if out["progress"] and writer else None,
                         checkpoint=checkpoint, resume_from=state, **exp.kwargs)
    except ValueError as err:  # e.g. the memory check, or output.trajectory_every
        raise config_error(err) from None
    if not writer:
        return None
    rho = contraction_factor(exp.robot, exp.estimate) if out["rho"] else float("nan")
    diverged = [b for b in range(exp.batch) if result.diverged[b]]
    summary = save_run(outdir, result, exp.gain_sets, rho=rho, config=cfg, reference=exp.kwargs["reference"],
                       extra_arrays=exp.grid, extra_summary={"diverged_runs": diverged},
                       extra_files=_extra_files(exp, out["figures"]))
    if path.is_file():
        path.unlink()  # the results are complete; summary.json marks them so
    grid_summary = exp.grid is not None and exp.batch > MAX_TRAJECTORY_RUNS
    print(format_grid_summary(summary["runs"]) if grid_summary else format_table(summary["runs"]))
    if diverged:
        print(f"diverged runs: {diverged} (their statistics stop at the divergence)")
    print(f"rho = {rho:.4f}; wall time of the engine call {result.wall_time:.1f} s; results in {outdir}")
    return summary
