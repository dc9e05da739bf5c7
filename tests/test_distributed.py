"""Multi-process JAX (jilc.engine.distributed): two processes on 127.0.0.1, one CPU
device each, with gloo collectives. A 2-process job equals a single-process one bit
for bit and only process 0 writes; a process that dies stops the other with one line
and exit status 3 within a bounded time; bad input (an unreachable coordinator,
process counts that differ, bad values) is refused the same way, before any work.

Each test starts fresh Python processes (each imports JAX: a few seconds), so the
cases are tiny (tests/distributed_worker.py: 6 runs, 126 samples, 4 iterations).
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jilc.app import run_job
from jilc.app.ranks import launch_rank
from jilc.engine import distributed

ROOT = Path(__file__).resolve().parents[1]
WORKER = ROOT / "tests" / "distributed_worker.py"
LIMIT = 300  # [s] a process may take at most (compiles are slow on a busy 2-core machine)
DEATH_TO_EXIT = 60  # [s] from a process's death to the other's exit, at most (peer_timeout is 5 s)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra) -> dict:
    env = dict(os.environ, JILC_HOST_DEVICES="1", PYTHONPATH=str(ROOT), **extra)
    env.pop("XLA_FLAGS", None)
    return env


def _start(args, env, cwd=ROOT):
    return subprocess.Popen([sys.executable, *map(str, args)], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait(procs) -> list:
    """(returncode, stdout, stderr, time it ended) of each process; kills all past LIMIT."""
    out, deadline = [None] * len(procs), time.monotonic() + LIMIT
    while any(o is None for o in out):
        for i, p in enumerate(procs):
            if out[i] is None and p.poll() is not None:
                ended = time.time()
                stdout, stderr = p.communicate()
                out[i] = (p.returncode, stdout, stderr, ended)
        if time.monotonic() > deadline:
            for p in procs:
                p.kill()
            pytest.fail(f"the processes did not end within {LIMIT} s")
        time.sleep(0.05)
    return out


def _error_lines(stderr: str) -> list:
    return [line for line in stderr.splitlines() if line.startswith("error: ")]


def _workers(tmp_path, mode="", counts=(2, 2), timeout=30):
    port, env = _port(), _env(JILC_TEST_TIMEOUT=str(timeout))
    procs = [_start([WORKER, pid, n, port, tmp_path / f"out{pid}.npz", mode], env) for pid, n in enumerate(counts)]
    return _wait(procs)


def test_bad_values_are_refused_before_anything_starts():
    for kwargs, match in [
        (dict(num_processes=0), r"^distributed\.num_processes: must be an integer >= 1, got 0$"),
        (dict(num_processes=2, process_id=2), r"^distributed\.process_id: must be an integer in \[0, 1\], got 2$"),
        (dict(coordinator_address="nohost", num_processes=2, process_id=0), r"^distributed\.coordinator: "),
        (dict(num_processes=2, process_id=True), r"^distributed\.process_id: "),
        (dict(coordinator_address="127.0.0.1:1", num_processes=2, process_id=0, timeout=0),
         r"^distributed\.timeout: "),
    ]:
        with pytest.raises(ValueError, match=match):
            distributed.initialize(**kwargs)
    # this test process has started JAX already: joining now is refused, in one line
    with pytest.raises(ValueError, match=r"^distributed: must be initialized before the first JAX operation"):
        distributed.initialize("127.0.0.1:1", 2, 1)
    assert distributed.initialize(num_processes=1) == distributed.Cluster(0, 1, None)  # one process: nothing starts
    assert distributed.process_count() == 1 and distributed.is_writer()


def test_launch_rank_reads_the_command_line_then_the_launchers_environment(monkeypatch):
    monkeypatch.setenv("SLURM_PROCID", "3")
    assert launch_rank(["sim.dt=0.01"]) == 0  # no distributed override: one process
    assert launch_rank(["distributed=cluster"]) == 3
    assert launch_rank(["distributed=cluster", "distributed.process_id=1"]) == 1


@pytest.mark.slow
def test_two_processes_equal_one_process_bit_for_bit_and_only_process_0_writes(tmp_path):
    """`python -m jilc distributed=cluster ...` in two processes: one run directory,
    written by process 0, whose every array equals a single-process job's."""
    port, run_dir = _port(), tmp_path / "two"
    common = ["-m", "jilc", "distributed=cluster", f"distributed.coordinator=127.0.0.1:{port}",
              "distributed.num_processes=2", "distributed.peer_timeout=10", "sim.dt=0.05", "ilc.max_iterations=3",
              "output.figures=false", "output.rho=false", "output.progress=false", f"hydra.run.dir={run_dir}"]
    cwd = tmp_path / "cwd"  # Hydra's default directories would land here: none must
    cwd.mkdir()
    start = time.perf_counter()
    results = _wait([_start([*common, f"distributed.process_id={pid}"], _env(), cwd) for pid in (0, 1)])
    wall = time.perf_counter() - start
    for rc, stdout, stderr, _ in results:
        assert rc == 0, stderr[-3000:]
    own = [line for line in results[1][1].splitlines() if not line.startswith("[Gloo]")]  # gloo's own note
    assert "results in" in results[0][1] and own == []  # process 1 prints nothing
    assert sorted(p.name for p in run_dir.iterdir()) == [".hydra", "histories.npz", "jilc.log", "summary.csv",
                                                          "summary.json"]
    assert list(cwd.iterdir()) == []

    cfg = _config(["sim.dt=0.05", "ilc.max_iterations=3", "output.figures=false", "output.rho=false",
                   "output.progress=false"])
    run_job(cfg, tmp_path / "one")
    with np.load(run_dir / "histories.npz") as two, np.load(tmp_path / "one" / "histories.npz") as one:
        assert sorted(two.files) == sorted(one.files)
        for key in one.files:
            np.testing.assert_array_equal(two[key], one[key], err_msg=key)
    print(f"2-process job wall time {wall:.1f} s")


def _config(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jilc.app import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"])
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.slow
@pytest.mark.parametrize("mode,rc1,why", [
    ("die-after-init", 9, r"process 1 sent no heartbeat for 5 s \(it died or hangs\); stopping process 0$"),
    ("die-after-iteration", 9, r"process 0 stopped \(a collective failed: did another process die\?\): "),
    ("raise-in-1", 3, r"process 1 failed \(distributed: process 1 stopped: ValueError: dt: must be in "),
])
def test_a_process_that_dies_stops_the_other_with_one_line(tmp_path, mode, rc1, why):
    """Process 1 exits abruptly (before its first computation, or after the first
    iteration) or fails on its own; process 0 exits with status 3 and one error
    line, in bounded time, and writes nothing."""
    (rc0, _, err0, end0), (rc, _, err1, end1) = _workers(tmp_path, mode)
    assert rc == rc1, err1[-3000:]
    assert rc0 == distributed.EXIT_DISTRIBUTED, err0[-3000:]
    lines = _error_lines(err0)
    assert len(lines) == 1 and lines[0].startswith("error: distributed: "), err0[-3000:]
    assert re.search(why, lines[0]), lines[0]
    assert end0 - end1 < DEATH_TO_EXIT
    assert not (tmp_path / "out0.npz").exists()  # no half-written result


@pytest.mark.slow
def test_a_failure_of_process_0_stops_the_others_with_one_line(tmp_path):
    """Process 0 serves the coordinator: failing, it waits for the others to read its
    failure, so that each of them ends with one line too (not JAX's abort)."""
    (rc0, _, err0, _), (rc1, _, err1, _) = _workers(tmp_path, "raise-in-0")
    assert rc0 == rc1 == distributed.EXIT_DISTRIBUTED, (err0[-2000:], err1[-2000:])
    assert _error_lines(err0) == [l for l in err0.splitlines() if l.startswith("error")]
    assert re.fullmatch(r"error: distributed: process 0 failed \(distributed: process 0 stopped: ValueError: dt: "
                        r"must be in .*\); stopping process 1", "\n".join(_error_lines(err1))), err1[-3000:]


@pytest.mark.slow
def test_differing_process_counts_stop_both_processes_in_one_line(tmp_path):
    """Processes started with 2 and 3 as the process count both stop once they meet
    (an unreachable coordinator: test_the_cli_refuses_bad_input_in_one_line_and_writes_nothing)."""
    for pid, (rc, _, err, _) in enumerate(_workers(tmp_path, counts=(2, 3))):
        assert rc == distributed.EXIT_DISTRIBUTED, err[-3000:]
        other = 1 - pid
        assert _error_lines(err) == [
            f"error: distributed.num_processes: process {other} was started with {(2, 3)[other]}, process {pid} "
            f"with {(2, 3)[pid]}; every process needs the same"], err[-3000:]


@pytest.mark.slow
def test_the_cli_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path):
    """`python -m jilc distributed=cluster ...`: a bad value exits 2 before anything
    starts; a process other than 0 whose coordinator never answers exits 3 after
    `distributed.timeout`; as processes other than 0, neither writes any file."""
    port = _port()
    bad = _start(["-m", "jilc", "distributed=cluster", "distributed.num_processes=2", "distributed.process_id=5",
                  f"hydra.run.dir={tmp_path / 'bad'}"], _env(), tmp_path)
    cwd = tmp_path / "lonely"
    cwd.mkdir()
    lonely = _start(["-m", "jilc", "distributed=cluster", f"distributed.coordinator=127.0.0.1:{port}",
                     "distributed.num_processes=2", "distributed.process_id=1", "distributed.timeout=3"], _env(), cwd)
    (rc_bad, _, err_bad, _), (rc_lonely, _, err_lonely, _) = _wait([bad, lonely])
    assert rc_bad == 2 and _error_lines(err_bad) == [
        "error: distributed.process_id: must be an integer in [0, 1], got 5"], err_bad[-3000:]
    assert not (tmp_path / "bad").exists()  # (its id is not 0: Hydra's files went to a scratch directory)
    assert rc_lonely == distributed.EXIT_DISTRIBUTED and _error_lines(err_lonely) == [
        f"error: distributed: process 1 could not join 2 processes through 127.0.0.1:{port} within 3 s "
        "(is every process started, with the same coordinator and num_processes, and is the coordinator "
        "reachable?)"], err_lonely[-3000:]
    assert list(cwd.iterdir()) == []
