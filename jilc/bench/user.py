"""``python -m jilc.bench.user``: the jobs users run, end to end, each from one command.

Beside the lane rates of ``python -m jilc.bench``, these rows time what a user waits
for, in a fresh subprocess each (compile, writing and start-up included), with its
peak RSS (``wait4``):

* ``grid``: ``python -m jilc grid=kp_lp output.figures=false`` (2048 runs): wall
  seconds, the engine call's seconds (``summary.json``), the lane usage of a streamed
  batch (``summary.json``'s ``lanes``: the share of lane-trials that were trials of a
  run, and of the runs' samples spent after their trial was cut), the bytes written;
  and, from the runs' recorded trial lengths (``histories.npz``: T_k and the cut flag of
  every trial) against those lane-samples, the share spent on runs already cut, split
  into the samples to the end of the run's own scan chunk and those spent waiting for
  the other lanes of its device (:func:`cut_from_trials`);
* ``calibration``: ``python -m jilc.calibrate calibration.samples=340
  calibration.refine_best=0 calibration.fine_dt=0``: variants per second
  (``calibration.json``'s ``variants_per_s``, the search's own clock) and per wall
  second;
* ``sweep``: ``python -m jilc -m +sweeps=gain_grid`` with the basic launcher and with
  ``hydra/launcher=batched``: the wall seconds of each and their ratio.

    python -m jilc.bench.user --json               # every row
    python -m jilc.bench.user --rows grid --json   # one
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROWS = ("grid", "calibration", "sweep")
GRID = ["grid=kp_lp", "output.figures=false", "output.progress=false"]
CALIBRATION = ["calibration.samples=340", "calibration.refine_best=0", "calibration.fine_dt=0"]
SWEEP = ["-m", "+sweeps=gain_grid", "output.figures=false", "output.progress=false"]


def _load() -> list:
    """The 1-, 5- and 15-minute load averages (the machine may be shared)."""
    return [round(x, 2) for x in os.getloadavg()]


def timed(argv: list, cwd: Path) -> dict:
    """Run ``python argv`` in ``cwd``: its wall seconds, peak RSS [MiB] (``wait4``) and
    load averages before and after; raises with its stderr's tail if it fails."""
    load = _load()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, *argv], cwd=cwd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    if proc.returncode:
        raise RuntimeError(f"{' '.join(argv)}: exit status {proc.returncode}\n{stderr[-3000:]}")
    return dict(command=" ".join(["python", *argv]), wall_s=wall, peak_rss_mb=usage.ru_maxrss / 1024.0,
                load_before=load, load_after=_load(), stdout_tail=stdout[-400:])


def _bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def cut_from_trials(stop_time, cut, T: float, N: int, run_samples: int, chunk: int) -> dict:
    """How the lane-samples ``run_samples`` that a streamed batch's runs executed
    (``Usage.run_samples``: each call's lanes of runs up to the chunk boundary after its
    last run alive on the device) were spent, from the runs' recorded trials alone
    (``stop_time`` T_k (B, K), NaN after a run's last trial, and ``cut`` (B, K)): a
    trial's own samples are j* = T_k / (T / N) if cut, else N + 1; the rest were spent
    after j* (after the cut, or an uncut trial's padding to whole chunks), first to the
    end of its own chunk of ``chunk`` samples (``rounding``), then waiting for the other
    lanes of its device (``waiting``)."""
    stop_time, cut = np.asarray(stop_time, np.float64), np.asarray(cut, bool)
    ran = np.isfinite(stop_time)
    j = np.where(cut, np.rint(np.where(ran, stop_time, 0.0) / (T / N)), N + 1)[ran].astype(np.int64)
    samples = -(-(N + 1) // chunk) * chunk  # the sample axis on device, whole chunks
    rounding = int(np.sum(np.minimum(samples, -(-j // chunk) * chunk) - j))
    own = int(j.sum())
    share = lambda x: x / max(1, run_samples)
    return dict(own_samples=own, cut_samples=run_samples - own, cut_share=share(run_samples - own),
                rounding_samples=rounding, rounding_share=share(rounding),
                waiting_share=share(run_samples - own - rounding), chunk=chunk, samples=N + 1)


def stream_calls(trials, lanes: int) -> int:
    """Calls of a stream of ``lanes`` lanes (one width) whose runs, in queue order, run
    ``trials`` trials each: before each call the free lanes take the next pending runs,
    a call runs one trial of every run in a lane, and the runs whose trials are done
    leave (executors/streaming.py's refill, counted on the host)."""
    pending, running, calls = list(np.asarray(trials, np.int64)[::-1]), [], 0
    while pending or running:
        while pending and len(running) < lanes:
            running.append(int(pending.pop()))
        running = [r - 1 for r in running if r > 1]
        calls += 1
    return calls


def lane_bounds(trials, lanes: int) -> dict:
    """The utilisation of one width of ``lanes`` lanes over runs of ``trials`` trials:
    in queue order (what the stream does), longest runs first (the best a queue order
    does when every lane starts a run in the first call: the tail is the short runs),
    and the ceiling no schedule of that width passes (every call full, and at least
    as many calls as the longest run's trials)."""
    t = np.asarray(trials, np.int64)
    total = int(t.sum())
    floor = max(-(-total // lanes), int(t.max()))
    return dict(lanes=lanes, run_trials=total, queue_order=total / (lanes * stream_calls(t, lanes)),
                longest_first=total / (lanes * stream_calls(np.sort(t)[::-1], lanes)),
                ceiling=total / (lanes * floor), max_trials=int(t.max()), mean_trials=float(t.mean()))


def grid_row(work: Path) -> dict:
    from ..engine.thresholds import CHUNK

    out = work / "grid"
    row = timed(["-m", "jilc", *GRID, f"hydra.run.dir={out}"], work)
    summary = json.loads((out / "summary.json").read_text())
    lanes = summary.get("lanes") or {}
    trials = bounds = None
    if lanes:
        with np.load(out / "histories.npz") as z:
            trials = cut_from_trials(z["stop_time"], z["cut"], float(z["T"]), len(z["t"]) - 1,
                                     lanes["run_samples"], CHUNK)
            bounds = lane_bounds(z["trials"], lanes["width"])
    return dict(row=row_name("grid"), **row, engine_s=summary["wall_time_s"], runs=len(summary["runs"]),
                utilisation=lanes.get("utilisation"), cut_share=lanes.get("cut_share"), lanes=lanes,
                cut_from_trials=trials, lane_bounds=bounds,
                histories_mb=(out / "histories.npz").stat().st_size / 2 ** 20, output_mb=_bytes(out) / 2 ** 20)


def calibration_row(work: Path) -> dict:
    out = work / "calibration"
    row = timed(["-m", "jilc.calibrate", *CALIBRATION, f"hydra.run.dir={out}"], work)
    search = json.loads((out / "calibration.json").read_text())
    node = search["config"].get("calibration", search["config"])
    K, dt = int(node.get("max_iterations", 40)), float(node.get("dt", 1e-3))
    with np.load(out / "calibration.npz") as z:  # a variant's 6 runs' iterations, max_iterations if not converged
        trials = np.minimum(np.asarray(z["iterations"], np.int64) + 1, K).sum(axis=1)
    samples = int(round(2 * np.pi / dt)) + 1
    return dict(row=row_name("calibration"), **row, variants=search["variants"], search_s=search["seconds"],
                variants_per_s=search["variants_per_s"], variants_per_wall_s=search["variants"] / row["wall_s"],
                trials_per_variant=float(trials.mean()), samples_per_trial=samples,
                trial_steps_per_variant=float(trials.mean()) * samples)


def sweep_jobs(sweep_dir: Path, wall_s: float) -> dict:
    """A multirun's jobs (sweep_summary.csv, one row per run), the seconds of its engine
    calls (each job's ``wall_time_s``; the jobs of one batched group report their shared
    call's, counted once) and the rest of its wall time per job."""
    with (sweep_dir / "sweep_summary.csv").open() as f:
        engine = {r["job"]: float(r["wall_time_s"]) for r in csv.DictReader(f) if r["status"] == "ok"}
    calls = sorted(set(engine.values()))
    return dict(jobs=len(engine), engine_s=float(sum(calls)), engine_calls=len(calls),
                outside_engine_per_job_s=(wall_s - sum(calls)) / max(1, len(engine)))


def sweep_row(work: Path) -> dict:
    basic = timed(["-m", "jilc", *SWEEP, f"hydra.sweep.dir={work / 'basic'}"], work)
    batched = timed(["-m", "jilc", *SWEEP, "hydra/launcher=batched", f"hydra.sweep.dir={work / 'batched'}"], work)
    basic.update(sweep_jobs(work / "basic", basic["wall_s"]))
    batched.update(sweep_jobs(work / "batched", batched["wall_s"]))
    return dict(row=row_name("sweep"), basic=basic, batched=batched, basic_s=basic["wall_s"],
                batched_s=batched["wall_s"], gain=basic["wall_s"] / batched["wall_s"])


def row_name(name: str) -> str:
    return f"user-{name}"


def user_rows(names, keep: Path | None = None) -> list:
    """The rows ``names`` (of :data:`ROWS`), each run in a temporary directory (in
    ``keep``, left there, if given)."""
    make = dict(grid=grid_row, calibration=calibration_row, sweep=sweep_row)
    rows = []
    where = (tempfile.TemporaryDirectory(prefix="jilc-bench-user-") if keep is None
             else contextlib.nullcontext(tempfile.mkdtemp(prefix="jilc-bench-user-", dir=keep)))
    with where as tmp:
        for name in names:
            work = Path(tmp) / name
            work.mkdir()
            rows.append(make[name](work))
            print(f"{name}: {json.dumps({k: v for k, v in rows[-1].items() if k != 'stdout_tail'})}",
                  file=sys.stderr)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jilc.bench.user", description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="*", default=list(ROWS), choices=ROWS)
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--keep", type=Path, default=None, help="leave the jobs' directories under this one")
    args = parser.parse_args(argv)
    out = {"user": user_rows(args.rows, args.keep)}
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
