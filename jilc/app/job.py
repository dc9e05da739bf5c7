"""One job: a config -> run_ilc -> a complete run directory (checkpointed, resumable)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..engine import distributed
from ..engine.gains import GAIN_FIELDS, Gains
from ..engine.loop import run_ilc
from ..model.robot import robot_batch_size
from ..results.atomic import staged_files
from ..results.rows import table_rows, write_csv
from ..results.run_dir import SUMMARY, load, save_run
from . import checkpoint as ckpt
from .console import Progress, format_grid_summary, format_table
from .errors import ConfigError, config_error
from .experiment import ARM_KEYS, Experiment, build_experiment
from .schema import typed_config

__all__ = ["MAX_TRAJECTORY_RUNS", "COMPLETE", "run_job", "plan_job", "run_engine", "write_job", "job_rho",
           "trajectory_every", "final_signals", "Checkpointer", "checkpointer", "log_start", "grid_rows"]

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

    After every ``output.checkpoint_every`` iterations, at least
    ``output.checkpoint_interval`` seconds after the last save, the loop state (u_k and
    the histories) is saved atomically to ``checkpoint.npz``. With ``resume=true`` a job
    whose results are complete is skipped, and an interrupted one continues from its
    checkpoint. summary.json is written last; the checkpoint is removed after it.
    (The batching launcher, hydra_plugins/jilc_batched_launcher, runs the same steps
    with one engine call for many jobs: :func:`plan_job`, :func:`run_engine`,
    :func:`write_job`.)

    In a multi-process run (:mod:`jilc.engine.distributed`) every process runs the
    engine call and only process 0 writes (and prints); the others return None.
    """
    outdir = Path(outdir)
    writer = distributed.is_writer()
    cfg, exp, state = plan_job(cfg, outdir)
    if state is COMPLETE:
        if not writer:
            return None
        print(f"complete, skipped: {outdir}")
        return load(outdir).summary
    if state is not None:
        log.info("resuming %s at iteration %d", outdir, int(state["next_k"]))
    saver = checkpointer(cfg, outdir)
    result = run_engine(cfg, exp, outdir, state, saver)
    return write_job(cfg, exp, result, outdir, checkpoints=saver.record(result.wall_time)) if writer else None


COMPLETE = "complete"  # plan_job's state of a job whose results are complete (resume=true)


def plan_job(cfg: dict, outdir) -> tuple:
    """``(typed config, Experiment, state)`` of a job: ``state`` is :data:`COMPLETE`
    (resume=true and summary.json is there), the checkpoint to resume from, or None.
    Raises :class:`ConfigError`; writes nothing."""
    outdir = Path(outdir)
    cfg = typed_config(cfg)
    exp = build_experiment(cfg)
    if _agreed(cfg["resume"] and (outdir / SUMMARY).is_file(), "complete"):
        return cfg, exp, COMPLETE
    path = outdir / ckpt.CHECKPOINT
    state = ckpt.load(path, _fingerprint(cfg)) if _agreed(cfg["resume"] and path.is_file(), "checkpoint") else None
    return cfg, exp, state


def _fingerprint(cfg: dict) -> str:
    """The checkpoint's fingerprint: every key but ``distributed`` (how many processes
    run the job changes no number)."""
    return ckpt.fingerprint({k: v for k, v in cfg.items() if k != "distributed"})


def trajectory_every(cfg: dict, exp: Experiment) -> int:
    """run_ilc's ``save_trajectories`` of a job (0 for batches of more than MAX_TRAJECTORY_RUNS)."""
    return cfg["output"]["trajectory_every"] if exp.batch <= MAX_TRAJECTORY_RUNS else 0


class Checkpointer:
    """run_ilc's ``checkpoint`` callback of a job (:func:`checkpointer`): the executors
    ask :meth:`due` after each call and build the state only when it is due; calling
    it saves the state (process 0 writes)."""

    def __init__(self, path: Path, fp: str, every: int, interval: float, writer: bool, processes: int = 1):
        self.path, self.fp, self.every, self.writer = path, fp, every, writer
        # a multi-process run gathers the state in every process: they must agree, so
        # there the iteration count alone decides
        self.interval = interval if processes == 1 else 0.0
        self.last = time.monotonic()  # the end of the last save (the job's start before the first)
        self.saves, self.seconds, self._asked = 0, 0.0, None

    def due(self, k: int) -> bool:
        """A save after call ``k`` (the next iteration, or the calls of a streamed queue)."""
        if self.every <= 0 or k % self.every:
            return False
        due = time.monotonic() - self.last >= self.interval
        self._asked = time.monotonic() if due else None
        return due

    def __call__(self, s: dict) -> None:  # called in every process (the state is gathered); process 0 saves
        if self.writer and self.every > 0:
            ckpt.save(self.path, s, self.fp)
        self.last = time.monotonic()
        self.saves += 1
        self.seconds += self.last - (self._asked if self._asked is not None else self.last)  # gathered + written
        self._asked = None

    def record(self, engine_seconds: float) -> dict:
        """What the checkpoints cost the engine call: saves, seconds (the state's gathering
        and writing, from :meth:`due` to the end of the save), their share of the call."""
        return dict(saves=self.saves, seconds=self.seconds, interval_s=self.interval,
                    share=self.seconds / engine_seconds if engine_seconds > 0 else 0.0)


def checkpointer(cfg: dict, outdir) -> Checkpointer:
    """run_ilc's ``checkpoint`` callback of a job: the state saved every
    ``output.checkpoint_every`` iterations, at least ``output.checkpoint_interval``
    seconds apart (docs/reliability.md: at most that much work and one call are lost)."""
    out = cfg["output"]
    if out["checkpoint_interval"] < 0:
        raise ConfigError(f"output.checkpoint_interval: must be >= 0 [s], got {out['checkpoint_interval']!r}")
    return Checkpointer(Path(outdir) / ckpt.CHECKPOINT, _fingerprint(cfg), out["checkpoint_every"],
                        float(out["checkpoint_interval"]), distributed.is_writer(), distributed.process_count())


def final_signals(cfg: dict, exp: Experiment) -> bool:
    """Whether histories.npz holds each run's last u and q: ``output.final_signals``,
    by default for batches of at most MAX_TRAJECTORY_RUNS runs."""
    asked = cfg["output"]["final_signals"]
    return exp.batch <= MAX_TRAJECTORY_RUNS if asked is None else bool(asked)


def log_start(exp: Experiment) -> None:
    """A job's first line in its log: what its engine call runs."""
    log.info("running %d runs (%s) at dt=%g, substeps=%d", exp.batch, ", ".join(sorted(set(exp.algorithms))),
             exp.kwargs["dt"], exp.kwargs["substeps"])


def run_engine(cfg: dict, exp: Experiment, outdir, state=None, saver: Checkpointer | None = None):
    """The job's engine call (checkpointed into ``outdir`` by ``saver``, default
    :func:`checkpointer`'s; resumed from ``state``): an IlcResult."""
    outdir = Path(outdir)
    out = cfg["output"]
    log_start(exp)
    writer = distributed.is_writer()
    if writer:
        outdir.mkdir(parents=True, exist_ok=True)
    try:
        return run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms),
                       save_trajectories=trajectory_every(cfg, exp),
                       progress=Progress(exp.kwargs["max_iterations"]) if out["progress"] and writer else None,
                       checkpoint=saver if saver is not None else checkpointer(cfg, outdir), resume_from=state,
                       **exp.kwargs)
    except ValueError as err:  # e.g. the memory check, or output.trajectory_every
        raise config_error(err) from None


def _certificates(cfg: dict, exp: Experiment) -> dict:
    cert = job_certificates(cfg, exp)
    return {} if cert is None else {"certificates": cert}


def job_rho(cfg: dict, exp: Experiment) -> float:
    """rho of (2.4) for the report (NaN with ``output.rho=false``)."""
    from ..model.contraction import contraction_factor

    return contraction_factor(exp.robot, exp.estimate) if cfg["output"]["rho"] else float("nan")


def job_certificates(cfg: dict, exp: Experiment) -> list | None:
    """Each run's convergence certificate (rho, sigma, rho_24; docs/laws.md#certificates) with
    ``output.certify``, else None."""
    if not cfg["output"].get("certify"):
        return None
    from ..engine.components.laws import LAWS
    from ..engine.options import RunOptions

    # the certificate is of the ideal arm's trial linearised along the reference: the
    # real-arm options (the encoder's noise, ...) and the stop rules play no part
    batch = {k for k, f in RunOptions.__dataclass_fields__.items() if f.metadata["batch"]} - {"law"} - set(ARM_KEYS)
    kwargs = {k: v for k, v in exp.kwargs.items() if k in batch}
    kwargs["law"] = exp.kwargs.get("law", "model_based")
    iterations = cfg["output"].get("certify_iterations", 200)
    first, which = _distinct_runs(exp, kwargs)  # runs that differ only in what plays no part: certified once
    if first is None:
        return _certify_rows(exp, exp.gains, kwargs, iterations)
    laws = kwargs["law"] if isinstance(kwargs["law"], (list, tuple)) else [kwargs["law"]] * exp.batch
    rows = [None] * len(first)
    # per-sample and trial-level laws apart: the per-sample runs' products then skip the CG
    for level in (False, True):
        part = [i for i, b in enumerate(first) if LAWS.resolve(laws[b]).trial_level == level]
        if part:
            idx = first[part]
            gains = Gains(*(np.asarray(g)[idx] for g in exp.gains))
            for i, row in zip(part, _certify_rows(exp, gains, _take(kwargs, idx, exp.batch), iterations)):
                rows[i] = row
    return [dict(rows[i]) for i in which]


def _certify_rows(exp: Experiment, gains, kwargs: dict, iterations: int) -> list:
    from ..engine.certify import certify

    try:
        cert = certify(exp.robot, exp.estimate, gains, iterations=iterations, **kwargs)
    except ValueError as err:
        raise config_error(err) from None
    return [{"rho": float(r), "sigma": float(s), "rho_24": float(r24), "rho_method": m}
            for r, s, r24, m in zip(cert.rho, cert.sigma, cert.rho_24, cert.rho_method)]


def _per_run(v, B: int) -> bool:
    """Whether an option's value is one per run (a list of B, or an array of leading axis B)."""
    return (isinstance(v, (list, tuple)) and len(v) == B) or (isinstance(v, np.ndarray) and v.ndim >= 1
                                                               and v.shape[0] == B)


def _take(kwargs: dict, idx, B: int) -> dict:
    """``kwargs`` with its per-run entries at ``idx``."""
    return {k: ([v[i] for i in idx] if isinstance(v, (list, tuple)) else v[idx]) if _per_run(v, B) else v
            for k, v in kwargs.items()}


def _distinct_runs(exp: Experiment, kwargs: dict) -> tuple:
    """(the first run of each distinct certificate input: gains and per-run options, each
    run's index into them), or (None, None) for a batch of model variants or of one run."""
    B = exp.batch
    if B < 2 or robot_batch_size(exp.robot) > 1 or robot_batch_size(exp.estimate) > 1:
        return None, None
    values = {**{k: v for k, v in kwargs.items() if _per_run(v, B)},
              **{f: np.asarray(g) for f, g in zip(GAIN_FIELDS, exp.gains)}}
    first, which, seen = [], [], {}
    for b in range(B):
        key = repr(sorted((k, np.asarray(v[b]).tolist()) for k, v in values.items()))
        if key not in seen:
            seen[key] = len(first)
            first.append(b)
        which.append(seen[key])
    return np.asarray(first), which


def write_job(cfg: dict, exp: Experiment, result, outdir, rho: float | None = None,
              checkpoints: dict | None = None) -> dict:
    """Write a job's directory from its engine result (summary.json last, the checkpoint
    removed after it) and print its table; returns the summary. ``rho``: the job's
    :func:`job_rho`, when the caller has it already; ``checkpoints``: what its checkpoints
    cost (:meth:`Checkpointer.record`), into summary.json (null where not measured: the
    batched launcher's jobs)."""
    outdir = Path(outdir)
    out = cfg["output"]
    rho = job_rho(cfg, exp) if rho is None else rho
    diverged = [b for b in range(exp.batch) if result.diverged[b]]
    summary = save_run(outdir, result, exp.gain_sets, rho=rho, config=cfg, reference=exp.kwargs["reference"],
                       extra_arrays=exp.grid,
                       extra_summary={"diverged_runs": diverged, **_certificates(cfg, exp),
                                      **({"lanes": result.lanes} if result.lanes else {}),
                                      "checkpoints": checkpoints},
                       signals=final_signals(cfg, exp),
                       extra_files=_extra_files(exp, out["figures"]))
    path = outdir / ckpt.CHECKPOINT
    if path.is_file():
        path.unlink()  # the results are complete; summary.json marks them so
    grid_summary = exp.grid is not None and exp.batch > MAX_TRAJECTORY_RUNS
    print(format_grid_summary(summary["runs"]) if grid_summary else format_table(summary["runs"]))
    if diverged:
        print(f"diverged runs: {diverged} (their statistics stop at the divergence)")
    print(f"rho = {rho:.4f}; wall time of the engine call {result.wall_time:.1f} s; results in {outdir}")
    return summary
