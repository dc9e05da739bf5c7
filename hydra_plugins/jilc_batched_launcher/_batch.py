"""The engine side of the batching launcher: jobs -> groups -> one run_ilc call per group -> each job's result.

Jobs share an engine call when :func:`group_key` agrees: what run_ilc takes as one
value for a whole batch (dt, substeps, T, dtype, max_iterations, the reference and
disturbance functions, saved trajectories, a box given or not) and what fixes the
compiled code (joint count and axes, shared kinematics, diagonal gains, the
disturbance placements present). Everything else (gains, masses, inertias,
friction, eps, mu, disturbance scale and placement, box, guard) goes per run, so a
job's runs in a group compute exactly what they compute alone: the results are
split per job and are equal bit for bit (tests/test_launchers.py).

(A module whose name starts with "_": Hydra's plugin scan does not import it.)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jilc.app.console import Progress
from jilc.app.experiment import Experiment
from jilc.app.job import checkpointer, trajectory_every
from jilc.engine import check_memory, prepare, run_ilc
from jilc.engine.gains import Gains
from jilc.model.robot import FIELD_NDIM, Robot

__all__ = ["Job", "group_key", "groups", "run_group", "take_runs", "take_state", "model_key"]

# IlcResult fields with a trial axis after the run axis (trimmed to the job's own trials).
PER_TRIAL = ("stop_time", "cut", "stop_joint", "max_abs_error", "error_norm_max", "traj")
SHARED = ("t", "traj_t", "dt", "substeps", "wall_time", "lanes")  # the same for every run of a call


@dataclass(frozen=True)
class Job:
    """One job of a sweep, planned: its typed config, Experiment and run directory."""

    num: int
    cfg: dict
    exp: Experiment
    outdir: Path


def _bytes(a) -> tuple:
    a = np.asarray(a, dtype=np.float64)
    return a.shape, a.tobytes()


def model_key(exp: Experiment) -> tuple:
    """The robot and estimate of a job as a hashable value (jobs with equal models share rho)."""
    return tuple(_bytes(x) for x in (*exp.robot, *exp.estimate))


def group_key(job: Job) -> tuple:
    """What must agree for two jobs to run in one engine call (see the module's docstring)."""
    exp, kw = job.exp, job.exp.kwargs
    args = {k: v for k, v in kw.items() if k != "max_iterations"}
    st = prepare(exp.robot, exp.estimate, exp.gains, list(exp.algorithms), **args).st  # checked before: no error
    return (st.n, st.N, st.substeps, st.dtype, st.shared_kinematics, st.feedback, st.plant.placements, st.q_order,
            st.reference, st.disturbance, _bytes(exp.robot.axes), _bytes(exp.estimate.axes),
            float(kw["dt"]), float(kw["T"]), int(kw["max_iterations"]), trajectory_every(job.cfg, exp),
            kw["bounds"] is None, kw["co_margin"] is None)


def _memory_ok(runs: int, exp: Experiment, every: int) -> bool:
    kw = exp.kwargs
    N = int(round(kw["T"] / kw["dt"]))
    M = len(range(0, N + 1, every)) if every else 0
    try:
        check_memory(runs, N, exp.robot.n, int(kw["max_iterations"]), M)
    except ValueError:
        return False
    return True


def groups(jobs, max_runs: int | None = None) -> list:
    """The jobs as groups (lists, in sweep order) of one engine call each: equal
    :func:`group_key`, at most ``max_runs`` runs (None: as many as fit in memory;
    a job larger than that is a group of its own)."""
    by_key = {}
    for job in jobs:
        by_key.setdefault(group_key(job), []).append(job)
    out = []
    for members in by_key.values():
        current, runs = [], 0
        for job in members:
            total = runs + job.exp.batch
            every = trajectory_every(job.cfg, job.exp)
            if current and ((max_runs is not None and total > max_runs) or not _memory_ok(total, job.exp, every)):
                out.append(current)
                current, runs = [], 0
            current.append(job)
            runs += job.exp.batch
        out.append(current)
    return sorted(out, key=lambda g: g[0].num)


def _per_run(jobs, key: str, shape=()) -> np.ndarray:
    """kwargs[key] of each job broadcast to (its runs, *shape) and concatenated."""
    return np.concatenate([np.broadcast_to(np.asarray(j.exp.kwargs[key], dtype=np.float64), (j.exp.batch, *shape))
                           for j in jobs])


def _models(jobs, which: str) -> Robot:
    """The jobs' robots (or estimates) as one batched Robot (a field equal in every run
    stays one value for the engine: it folds into the code as in a job alone)."""
    fields = {}
    for f, d in FIELD_NDIM.items():
        values = [np.asarray(getattr(getattr(j.exp, which), f), dtype=np.float64) for j in jobs]
        fields[f] = np.concatenate([np.broadcast_to(v, (j.exp.batch,) + v.shape[v.ndim - d:])
                                    for j, v in zip(jobs, values)])
    return Robot(**fields)


def concat_args(jobs) -> tuple:
    """run_ilc's (robot, estimate, gains, algorithms, kwargs) of a group's runs, job after job."""
    first = jobs[0].exp.kwargs
    n = jobs[0].exp.robot.n
    gains = Gains(*[np.concatenate([np.asarray(getattr(j.exp.gains, f)) for j in jobs]) for f in Gains._fields])
    algorithms = [a for j in jobs for a in j.exp.algorithms]
    kw = {k: first[k] for k in ("dt", "substeps", "max_iterations", "T", "dtype", "reference", "disturbance")}
    kw.update(eps=_per_run(jobs, "eps"), mu=_per_run(jobs, "mu"), disturbance_scale=_per_run(jobs, "disturbance_scale"),
              divergence_guard=_per_run(jobs, "divergence_guard"))
    placements = []
    for j in jobs:
        p = j.exp.kwargs["disturbance_placement"]
        placements += [p] * j.exp.batch if isinstance(p, str) else list(p)
    kw["disturbance_placement"] = placements
    kw["co_margin"] = None if first["co_margin"] is None else _per_run(jobs, "co_margin")
    kw["bounds"] = None if first["bounds"] is None else tuple(
        np.concatenate([np.broadcast_to(np.asarray(j.exp.kwargs["bounds"][i], dtype=np.float64), (j.exp.batch, n))
                        for j in jobs]) for i in range(2))
    return _models(jobs, "robot"), _models(jobs, "estimate"), gains, algorithms, kw


def take_runs(result, rows: slice):
    """The IlcResult of the runs ``rows`` of ``result``, per-trial arrays trimmed to
    those runs' own trials: what run_ilc returns for these runs alone."""
    K = int(np.max(result.iterations[rows])) + 1
    out = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if f.name in SHARED or v is None:
            out[f.name] = v
        elif f.name == "excursion":
            out[f.name] = {k: a[rows, :K] for k, a in v.items()}
        elif f.name == "gains":
            out[f.name] = Gains(*[np.asarray(m)[rows] for m in v])
        elif f.name in PER_TRIAL:
            out[f.name] = v[rows, :K]
        else:
            out[f.name] = tuple(v[rows]) if isinstance(v, tuple) else v[rows]
    return dataclasses.replace(result, **out)


def take_state(state: dict, rows: slice) -> dict:
    """The loop state (LoopState.to_dict) of the runs ``rows``: u has its run axis second."""
    return {k: v if np.ndim(v) == 0 else v[:, rows] if k == "u" else v[rows] for k, v in state.items()}


def _rows(jobs) -> list:
    out, start = [], 0
    for j in jobs:
        out.append(slice(start, start + j.exp.batch))
        start += j.exp.batch
    return out


def run_group(jobs) -> list:
    """One engine call for the runs of ``jobs`` (a group of :func:`groups`); each job's
    checkpoint is saved into its own directory. Returns each job's IlcResult."""
    robot, estimate, gains, algorithms, kw = concat_args(jobs)
    rows = _rows(jobs)
    for j in jobs:
        j.outdir.mkdir(parents=True, exist_ok=True)
    saves = [checkpointer(j.cfg, j.outdir) for j in jobs]

    def checkpoint(state: dict) -> None:
        for save, r in zip(saves, rows):
            save(take_state(state, r))

    checkpoint.due = lambda k: any(save.due(k) for save in saves)  # then every job's share is saved

    show = any(j.cfg["output"]["progress"] for j in jobs)
    result = run_ilc(robot, estimate, gains, algorithms, save_trajectories=trajectory_every(jobs[0].cfg, jobs[0].exp),
                     progress=Progress(kw["max_iterations"]) if show else None, checkpoint=checkpoint, **kw)
    return [take_runs(result, r) for r in rows]
