"""kill -9 in the middle of a job, then ``resume=true``: the results of an uninterrupted run.

Each test starts the CLI in a subprocess whose checkpoint save hangs at its Nth save
(the work since the last save exists in memory only), polls until that moment with
``checkpoint.npz`` on disk, sends SIGKILL, and resumes from what is on disk:

* a lockstep batch (6 runs, 2 devices) killed after iteration 4 with its checkpoint of
  iterations 0 to 3 on disk (one run over, five with trials to run): resumed with
  resume=true (the CLI's job, in this process), bit for bit the uninterrupted run;
* a streamed queue (the same 6 runs through 4 lanes) killed with runs finished, in
  lanes and pending: resumed, bit for bit the uninterrupted lockstep run;
* a group of the batching launcher (2 jobs, 12 runs in one engine call) killed in the
  middle of its trials: the rerun multirun with resume=true (a subprocess) resumes
  each job alone from its share to the job's result alone (floats to
  tests/test_launchers.py's ROUNDING: the group's first trials ran in a batch compiled
  apart).

A resume logs "resuming DIR at iteration K", which each test checks: a rerun from
scratch would give the same results too.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import jilc.engine.planner as planner
from jilc.app import run_job
from jilc.results import load
from tests.test_app import _compose

pytestmark = pytest.mark.slow  # subprocesses of the CLI

# 3 gain sets x (BEA, CO): at dt = 0.02 the runs stop after 9, 7, 9, 8, 9 and 3 trials
# (run 1, 3 and 5 meet the goal, the others run to max_iterations).
JOB = ["gain_sets=[set1,set2,set3]", "sim.dt=0.02", "ilc.max_iterations=10", "ilc.mu=0.05", "output.figures=false",
       "output.rho=false", "output.progress=false", "output.trajectory_every=0", "output.checkpoint_interval=0"]
LANES = 4  # the streamed test's lanes (2 per device): fewer than the runs, so some wait

# The CLI with two test hooks: with LANES > 0 the planner streams this small batch
# through LANES lanes (engine/thresholds.py's STREAM_BATCH and STREAM_LANES, as the
# planner reads them); the HANG-th checkpoint save writes nothing, leaves a file
# "hanging" beside the checkpoint and sleeps, the kill's moment.
HOOKED_CLI = """
import sys, time
from pathlib import Path
import jilc.app.checkpoint as c
import jilc.engine.planner as planner
lanes, hang = int(sys.argv[1]), int(sys.argv[2])
if lanes:
    planner.STREAM_BATCH, planner.STREAM_LANES = 1, lanes
save, saves = c.save, []
def save_or_hang(path, state, fp):
    saves.append(path)
    if saves.count(path) == hang:
        Path(path).with_name("hanging").write_text(str(int(state["next_k"])))
        time.sleep(600)
    save(path, state, fp)
c.save = save_or_hang
from jilc.app.cli import cli
cli(sys.argv[3:])
"""


def _env():
    env = dict(os.environ, PYTHONUNBUFFERED="1", JILC_HOST_DEVICES="2")  # the devices of the in-process reference
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def _hooked(args, lanes=0, hang=0) -> list:
    return [sys.executable, "-c", HOOKED_CLI, str(lanes), str(hang), *args]


def _kill_at_hang(args, cwd: Path, hanging: list, lanes=0, hang=1) -> None:
    """Run the hooked CLI until every file ``hanging`` exists, each with a
    checkpoint.npz beside it, then SIGKILL it."""
    with open(cwd / "killed.err", "w") as err:
        proc = subprocess.Popen(_hooked(args, lanes, hang), cwd=cwd, env=_env(), stdout=subprocess.DEVNULL,
                                stderr=err)
        try:
            deadline = time.monotonic() + 300
            while not all(h.is_file() and h.with_name("checkpoint.npz").is_file() for h in hanging):
                assert proc.poll() is None, (cwd / "killed.err").read_text()[-3000:]
                assert time.monotonic() < deadline
                time.sleep(0.01)
            os.kill(proc.pid, signal.SIGKILL)
            assert proc.wait(timeout=60) == -signal.SIGKILL
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _resume_here(run: Path, caplog) -> str:
    """``resume=true`` of the job in ``run``, in this process (jilc.app.run_job, the
    CLI's job): what it logged."""
    with caplog.at_level(logging.INFO, logger="jilc"):
        run_job(_compose([*JOB, "resume=true"]), run)
    return caplog.text


def _equal(a: Path, b: Path, rtol=0.0) -> None:
    x, y = load(a), load(b)
    if rtol:
        assert [r["iterations"] for r in x.runs] == [r["iterations"] for r in y.runs]
    else:
        assert x.runs == y.runs
    assert sorted(x.arrays) == sorted(y.arrays)
    for key in y.arrays:
        if rtol and y[key].dtype.kind == "f":
            np.testing.assert_allclose(x[key], y[key], rtol=rtol, atol=1e-14, err_msg=key)
        else:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted job, in this process (lockstep, 2 devices)."""
    out = tmp_path_factory.mktemp("reference")
    run_job(_compose(JOB), out)
    return out


def test_the_runs_stop_at_different_trials(reference):
    runs = load(reference).runs
    assert [r["iterations"] for r in runs] == [9, 7, 9, 8, 9, 3]
    assert [r["converged"] for r in runs] == [False, True, False, True, False, True]


def test_a_lockstep_batch_killed_mid_run_resumes_to_the_uninterrupted_results(reference, tmp_path, caplog):
    run = tmp_path / "run"
    args = [*JOB, f"hydra.run.dir={run}"]
    _kill_at_hang(args, tmp_path, [run / "hanging"], hang=5)
    assert (run / "hanging").read_text() == "5"  # iteration 4 had run when it was killed
    with np.load(run / "checkpoint.npz") as z:
        # on disk: iterations 0 to 3; run 5 is over (3 trials), the others have trials to run
        assert int(z["next_k"]) == 4 and z["active"].tolist() == [True] * 5 + [False]
    assert not (run / "summary.json").exists()
    assert f"resuming {run} at iteration 4" in _resume_here(run, caplog)
    _equal(run, reference)
    assert not (run / "checkpoint.npz").exists()


def test_a_streamed_queue_killed_mid_queue_resumes_to_the_uninterrupted_results(reference, tmp_path, caplog,
                                                                                monkeypatch):
    run = tmp_path / "run"
    args = [*JOB, f"hydra.run.dir={run}"]
    _kill_at_hang(args, tmp_path, [run / "hanging"], lanes=LANES, hang=9)
    with np.load(run / "checkpoint.npz") as z:
        assert int(z["streamed"]) == 1
        active, iterations, next_k = z["active"], z["iterations"], int(z["next_k"])
    finished, pending = ~active, active & (iterations < 0)
    in_lanes = active & (iterations >= 0)
    assert finished.any() and pending.any() and in_lanes.any(), (active, iterations)
    assert not (run / "summary.json").exists()
    monkeypatch.setattr(planner, "STREAM_LANES", LANES)  # the killed run's lanes (a streamed checkpoint streams)
    assert f"resuming {run} at iteration {next_k}" in _resume_here(run, caplog)
    _equal(run, reference)  # a run's trials read nothing of the other lanes: lockstep's bits


def test_a_batched_launcher_group_killed_mid_run_resumes_each_job(reference, tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *JOB, "gains.learning_scale=1.0,1.25", "hydra/launcher=batched", f"hydra.sweep.dir={sweep}"]
    jobs = [sweep / "0", sweep / "1"]
    _kill_at_hang(args, tmp_path, [jobs[0] / "hanging"], hang=4)  # job 0's share of save 4 hangs, job 1's waits
    for job in jobs:
        with np.load(job / "checkpoint.npz") as z:
            assert int(z["next_k"]) == 3 and z["active"].all()  # mid-group: trials still to run
        assert not (job / "summary.json").exists()
    proc = subprocess.run(_hooked([*args, "resume=true"]), cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for job in jobs:  # each job alone, from its share
        assert f"resuming {job} at iteration 3" in (job / "jilc.log").read_text()
    alone = tmp_path / "alone"
    run_job(_compose([*JOB, "gains.learning_scale=1.25"]), alone)
    for job, ref in zip(jobs, (reference, alone)):
        _equal(job, ref, rtol=1e-8)  # tests/test_launchers.py's ROUNDING
        assert not (job / "checkpoint.npz").exists()
