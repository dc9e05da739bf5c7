"""The batching launcher's launch: compose every job, group the runnable ones, one
engine call per group, every job's directory as the basic launcher writes it.

What Hydra's ``run_job`` (hydra/core/utils.py) does for one job is split in two,
:func:`_open` (output dir, ``.hydra/`` files, the job's log file, ``on_job_start``)
and :func:`_close` (the job's work, ``on_job_end``, its JobReturn), so that a
group's jobs are all open around their shared engine call. A job that cannot join
a group (a config error, complete with resume=true, a checkpoint to resume from,
alone in its group, or a group whose engine call refuses its batch) runs through
Hydra's ``run_job`` and jilc's task function, exactly as with the basic launcher.
"""

from __future__ import annotations

import copy
import logging
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import (
    JobReturn,
    JobRuntime,
    JobStatus,
    _flush_loggers,
    _save_config,
    configure_log,
    env_override,
    filter_overrides,
    run_job,
    setup_globals,
)
from omegaconf import OmegaConf, open_dict, read_write

from jilc.app.cli import EXIT_SIGNAL, Interrupted, guarded_job, raise_interrupted
from jilc.app.job import job_rho, log_start, plan_job, run_engine, write_job

from . import _batch

log = logging.getLogger(__name__)

__all__ = ["launch"]


@dataclass
class _Open:
    """A job between :func:`_open` and :func:`_close`."""

    config: object  # the job's DictConfig (hydra node included)
    ret: JobReturn
    job: _batch.Job
    plain: dict  # the job's config as main() sees it


def _output_dir(config) -> str:
    """The job's directory, as run_job computes it (hydra.sweep.dir / hydra.sweep.subdir)."""
    HydraConfig.instance().set_config(config)
    out = os.path.join(str(OmegaConf.select(config, "hydra.sweep.dir")),
                       str(OmegaConf.select(config, "hydra.sweep.subdir")))
    with read_write(config.hydra.runtime), open_dict(config.hydra.runtime):
        config.hydra.runtime.output_dir = os.path.abspath(out)
    HydraConfig.instance().set_config(config)
    return out


def _task_config(config):
    task_cfg = copy.deepcopy(config)
    with read_write(task_cfg), open_dict(task_cfg):
        del task_cfg["hydra"]
    return task_cfg


def _plan(config, num: int):
    """The job as an :class:`_batch.Job` and its plain config, or None when it runs
    alone (through run_job and the task function)."""
    saved = HydraConfig.instance().cfg
    try:
        outdir = Path(_output_dir(config)).absolute()
        plain = OmegaConf.to_container(_task_config(config), resolve=True)
        cfg, exp, state = plan_job(plain, outdir)
    except Exception:  # a bad config (or anything else): the basic path reports it the basic way
        return None
    finally:
        HydraConfig.instance().cfg = saved
    if state is not None:  # COMPLETE (skipped) or a checkpoint to resume from
        return None
    return _batch.Job(num=num, cfg=cfg, exp=exp, outdir=outdir), plain


def _open(launcher, config, job: _batch.Job, plain: dict) -> _Open:
    """run_job up to the task function: output dir, .hydra/ files, the job's log, on_job_start."""
    saved = HydraConfig.instance().cfg
    try:
        output_dir = _output_dir(config)
        ret = JobReturn()
        task_cfg = _task_config(config)
        ret.cfg = task_cfg
        hydra_cfg = copy.deepcopy(HydraConfig.instance().cfg)
        ret.hydra_cfg = hydra_cfg
        ret.overrides = OmegaConf.to_container(config.hydra.overrides.task)
        Path(output_dir).mkdir(parents=True, exist_ok=True)
        ret.working_dir = output_dir if hydra_cfg.hydra.job.chdir else os.getcwd()
        configure_log(config.hydra.job_logging, config.hydra.verbose)
        if config.hydra.output_subdir is not None:
            hydra_output = Path(config.hydra.runtime.output_dir) / Path(config.hydra.output_subdir)
            _save_config(task_cfg, "config.yaml", hydra_output)
            _save_config(hydra_cfg, "hydra.yaml", hydra_output)
            _save_config(config.hydra.overrides.task, "overrides.yaml", hydra_output)
        with env_override(hydra_cfg.hydra.job.env_set):
            launcher.hydra_context.callbacks.on_job_start(config=config, task_function=launcher.task_function)
        log_start(job.exp)  # the first line of the job's jilc.log, as alone
        return _Open(config=config, ret=ret, job=job, plain=plain)
    finally:
        HydraConfig.instance().cfg = saved


def _close(launcher, o: _Open, work) -> JobReturn:
    """run_job from the task function on: ``work()`` with main()'s statuses (failed.json
    for a ConfigError), the JobReturn, on_job_end."""
    saved, cwd = HydraConfig.instance().cfg, os.getcwd()
    config, ret = o.config, o.ret
    try:
        HydraConfig.instance().set_config(config)
        configure_log(config.hydra.job_logging, config.hydra.verbose)  # the job's log file again
        if ret.hydra_cfg.hydra.job.chdir:
            os.chdir(ret.working_dir)
        with env_override(ret.hydra_cfg.hydra.job.env_set):
            try:
                guarded_job(work, o.plain, o.job.outdir, multirun=True)
                ret.return_value = None  # what jilc's task function returns
                ret.status = JobStatus.COMPLETED
            except Exception as e:
                ret.return_value = e
                ret.status = JobStatus.FAILED
        ret.task_name = JobRuntime.instance().get("name")
        _flush_loggers()
        launcher.hydra_context.callbacks.on_job_end(config=config, job_return=ret)
        return ret
    finally:
        HydraConfig.instance().cfg = saved
        os.chdir(cwd)


def _alone(launcher, config) -> JobReturn:
    """The basic launcher's way: Hydra's run_job with jilc's task function."""
    ret = run_job(hydra_context=launcher.hydra_context, task_function=launcher.task_function, config=config,
                  job_dir_key="hydra.sweep.dir", job_subdir_key="hydra.sweep.subdir")
    configure_log(launcher.config.hydra.hydra_logging, launcher.config.hydra.verbose)
    return ret


def _run_group(launcher, members) -> list:
    """One engine call for a group's jobs; each job's directory written from its share."""
    opened = [_open(launcher, config, job, plain) for config, (job, plain) in members]
    configure_log(launcher.config.hydra.hydra_logging, launcher.config.hydra.verbose)
    jobs = [o.job for o in opened]
    runs = sum(j.exp.batch for j in jobs)
    log.info("jobs %s: %d runs in one engine call", ",".join(str(j.num) for j in jobs), runs)
    previous = {sig: signal.signal(sig, raise_interrupted) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        results = _batch.run_group(jobs)
    except Interrupted as err:
        print(f"\ninterrupted ({err}); finished iterations are in checkpoint.npz of jobs "
              f"{', '.join(str(j.outdir) for j in jobs)}; rerun the same command with resume=true to continue",
              file=sys.stderr)
        sys.exit(EXIT_SIGNAL[str(err)])
    except ValueError as err:  # e.g. the memory check: each job runs alone, with its own errors
        log.warning("the batch of jobs %s was refused (%s); they run one by one", ",".join(str(j.num) for j in jobs),
                    err)
        results = [None] * len(jobs)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    rhos = {}  # rho once per model (the jobs of a sweep often share robot and estimate)
    rets = []
    for o, result in zip(opened, results):
        job = o.job
        if result is None:
            def work(job=job):
                write_job(job.cfg, job.exp, run_engine(job.cfg, job.exp, job.outdir), job.outdir)
        else:
            def work(job=job, result=result):
                key = (_batch.model_key(job.exp), job.cfg["output"]["rho"])
                if key not in rhos:
                    rhos[key] = job_rho(job.cfg, job.exp)
                write_job(job.cfg, job.exp, result, job.outdir, rho=rhos[key])
        rets.append(_close(launcher, o, work))
        configure_log(launcher.config.hydra.hydra_logging, launcher.config.hydra.verbose)
    return rets


def launch(launcher, job_overrides, initial_job_idx: int) -> list:
    """Hydra's Launcher.launch: the JobReturn of every job, in the sweep's order."""
    setup_globals()
    config = launcher.config
    configure_log(config.hydra.hydra_logging, config.hydra.verbose)
    Path(str(config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
    log.info(f"Launching {len(job_overrides)} jobs in batches")
    configs, planned = {}, {}
    for idx, overrides in enumerate(job_overrides):
        idx = initial_job_idx + idx
        log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
        sweep_config = launcher.hydra_context.config_loader.load_sweep_config(config, list(overrides))
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = idx
            sweep_config.hydra.job.num = idx
        configs[idx] = sweep_config
        planned[idx] = _plan(sweep_config, idx)
    batchable = [p[0] for p in planned.values() if p is not None]
    units = [[j.num for j in g] for g in _batch.groups(batchable, launcher.max_runs) if len(g) > 1]
    grouped = {idx for unit in units for idx in unit}
    units += [[idx] for idx in configs if idx not in grouped]  # each alone, the basic launcher's way
    returns = {}
    for unit in sorted(units, key=lambda u: u[0]):
        if len(unit) == 1:
            returns[unit[0]] = _alone(launcher, configs[unit[0]])
        else:
            for idx, ret in zip(unit, _run_group(launcher, [(configs[i], planned[i]) for i in unit])):
                returns[idx] = ret
    return [returns[idx] for idx in sorted(returns)]
