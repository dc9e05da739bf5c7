"""Launchers: the batching launcher (hydra/launcher=batched) writes what the basic launcher
writes, with one engine call per group; the joblib launcher (hydra/launcher=processes)
sets each worker up and gives the basic launcher's results; the SLURM config composes
with its setup lines; a launcher naming a missing plugin is a one-line error."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from jilc.app import CONFIG_DIR, ROOT, build_experiment
from jilc.app.cli import worker_environment
from jilc.app.schema import typed_config

pytestmark = pytest.mark.slow  # Hydra multiruns of the CLI in subprocesses

# The small sweep: 2 learning scales x 3 estimate mass scales; mass scale -1 is refused
# (2 failed jobs), the 4 others differ in gains and in the estimate's masses (per-run
# model leaves for the engine) and share one engine call under the batching launcher.
# No figures (they cost more than the rest of such a job; they are drawn by the same writer
# from the histories compared below).
SMALL = ["sim.dt=0.05", "ilc.max_iterations=3", "output.progress=false", "output.rho=false", "output.figures=false",
         "gain_sets=[set1]"]
SWEEP = ["gains.learning_scale=0.75,1.25", "estimate.mass_scale=0.9,1.0,-1"]
OK_JOBS, FAILED_JOBS = ["0", "1", "3", "4"], ["2", "5"]

# Ignored when comparing two sweeps' files: the parts that name the launcher, the sweep
# directory or a time. Everything else is compared byte for byte (PNGs included) and
# histories.npz array by array, bit for bit.
IGNORED_FILES = {".hydra/hydra.yaml",  # the launcher, the sweep directory, hydra.runtime
                 "jilc.log",  # its lines' timestamps
                 "multirun.yaml"}  # the launcher and the sweep directory
IGNORED_SUMMARY_FIELDS = {"wall_time_s", "checkpoints"}  # summary.json (measured); wall_time_s: also in sweep_summary.csv

# Runs the CLI counting the engine calls (the batch size of each), printed at exit.
COUNTING_CLI = """
import atexit, functools, sys
import jilc.engine, jilc.engine.loop as loop
original, calls = loop.run_ilc, []
@functools.wraps(original)  # the same signature (the schema reads run_ilc's defaults)
def counted(robot, estimate, gains, algorithm, **kw):
    calls.append(len(algorithm))
    return original(robot, estimate, gains, algorithm, **kw)
loop.run_ilc = jilc.engine.run_ilc = counted
import jilc.app.job
jilc.app.job.run_ilc = counted
atexit.register(lambda: print("engine calls:", calls, flush=True))
from jilc.app.cli import cli
cli(sys.argv[1:])
"""


def _cli(args, cwd, counting=False):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("HYDRA_FULL_ERROR", None)
    head = ["-c", COUNTING_CLI] if counting else ["-m", "jilc"]
    return subprocess.run([sys.executable, *head, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def _engine_calls(proc) -> list:
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("engine calls:")]
    return json.loads(line.split(":", 1)[1])


def _compose(overrides=(), hydra=False):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"],
                      return_hydra_config=hydra)
    return cfg if hydra else OmegaConf.to_container(cfg, resolve=True)


def _files(d: Path) -> set:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}


# One engine call of every job's runs (2 devices, 4 runs each) and one call per job (2
# runs, one device) are compiled for different batch sizes per device, which round
# differently (engine/runtime.py): floats agree to this, everything else exactly. The
# sweep has a run that diverges (|e| near 1e12 rad), which amplifies the difference to
# 5e-9 relative (measured).
ROUNDING = 1e-8


def _close(x, y) -> bool:
    """JSON-like values equal, floats (and numbers written as text) to ROUNDING."""
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(_close(x[k], y[k]) for k in x)
    if isinstance(x, list):
        return isinstance(y, list) and len(x) == len(y) and all(_close(u, v) for u, v in zip(x, y))
    if isinstance(x, str) and isinstance(y, str) and x != y:
        try:
            x, y = float(x), float(y)
        except ValueError:
            return False
    if isinstance(x, float) or isinstance(y, float):
        return bool(np.isclose(x, y, rtol=ROUNDING, atol=1e-14, equal_nan=True))
    return x == y


def _same_job_dir(a: Path, b: Path) -> None:
    """Two job directories hold the same files with the same contents (but the ignored)."""
    names = {f for f in _files(a) if f not in IGNORED_FILES}
    assert names == {f for f in _files(b) if f not in IGNORED_FILES}, (a, b)
    for name in sorted(names):
        if name == "histories.npz":
            with np.load(a / name) as x, np.load(b / name) as y:
                assert x.files == y.files
                for k in x.files:
                    assert x[k].dtype == y[k].dtype and x[k].shape == y[k].shape, (name, k)
                    if x[k].dtype.kind == "f":
                        np.testing.assert_allclose(x[k], y[k], rtol=ROUNDING, atol=1e-14, err_msg=f"{a} {k}")
                    else:
                        assert x[k].tobytes() == y[k].tobytes(), (a, k)
        elif name == "summary.json":
            x, y = (json.loads((d / name).read_text()) for d in (a, b))
            for field in IGNORED_SUMMARY_FIELDS:
                x.pop(field), y.pop(field)
            assert _close(x, y), a
        elif name.endswith(".csv"):
            x, y = ((d / name).read_text().splitlines() for d in (a, b))
            assert _close([r.split(",") for r in x], [r.split(",") for r in y]), (a, name)
        else:
            assert (a / name).read_bytes() == (b / name).read_bytes(), (a, name)


def _sweep_rows(path: Path) -> list:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k not in IGNORED_SUMMARY_FIELDS} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """The small sweep with the basic launcher and with the batching launcher."""
    root = tmp_path_factory.mktemp("sweeps")
    out = {}
    for name, extra in [("basic", []), ("batched", ["hydra/launcher=batched"])]:
        args = ["-m", *SMALL, *SWEEP, *extra, f"hydra.sweep.dir={root / name}"]
        proc = _cli(args, cwd=root, counting=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        out[name] = (root / name, proc, args)
    return out


def test_batched_launcher_writes_what_the_basic_launcher_writes_in_one_engine_call(sweeps):
    (basic, bproc, _), (batched, proc, _) = sweeps["basic"], sweeps["batched"]
    assert _engine_calls(bproc) == [2, 2, 2, 2]  # one call per job
    assert _engine_calls(proc) == [8]  # the 4 runnable jobs' 2 runs each: one call
    assert sorted(p.name for p in basic.iterdir() if p.is_dir()) == sorted(OK_JOBS + FAILED_JOBS)
    assert _files(basic) == _files(batched)
    for job in OK_JOBS + FAILED_JOBS:
        _same_job_dir(basic / job, batched / job)
    for job in OK_JOBS:
        assert (batched / job / "summary.json").is_file() and (batched / job / "histories.npz").is_file()
        assert not (batched / job / "checkpoint.npz").exists()
        assert "running 2 runs (bea, co) at dt=0.05" in (batched / job / "jilc.log").read_text()
    for job in FAILED_JOBS:
        failed = json.loads((batched / job / "failed.json").read_text())
        assert failed["error"].startswith("estimate.mass_scale") and not (batched / job / "summary.json").exists()
    rows = _sweep_rows(batched / "sweep_summary.csv")
    assert _close(rows, _sweep_rows(basic / "sweep_summary.csv"))
    assert [(r["job"], r["status"]) for r in rows] == [(j, "ok") for j in OK_JOBS for _ in range(2)] + [
        (j, "failed") for j in FAILED_JOBS]
    assert list(rows[0])[:4] == ["job", "status", "gains.learning_scale", "estimate.mass_scale"]
    assert proc.stderr.count("error: estimate.mass_scale") == 2  # as the basic launcher prints them


def test_batched_launcher_resume_skips_complete_jobs(sweeps):
    batched, _, args = sweeps["batched"]
    before = {j: (batched / j / "summary.json").stat().st_mtime_ns for j in OK_JOBS}
    again = _cli([*args, "resume=true"], cwd=batched.parent, counting=True)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("complete, skipped") == len(OK_JOBS) and _engine_calls(again) == []
    assert {j: (batched / j / "summary.json").stat().st_mtime_ns for j in OK_JOBS} == before
    assert [r["status"] for r in _sweep_rows(batched / "sweep_summary.csv")].count("failed") == len(FAILED_JOBS)


def _jobs(overrides_of_jobs, tmp_path):
    from hydra_plugins.jilc_batched_launcher._batch import Job

    jobs = []
    for num, overrides in enumerate(overrides_of_jobs):
        cfg = typed_config(_compose(overrides))
        jobs.append(Job(num=num, cfg=cfg, exp=build_experiment(cfg), outdir=tmp_path / str(num)))
    return jobs


def _sweep_jobs(preset: str) -> list:
    """The overrides of each job of ``python -m jilc -m +sweeps=PRESET`` (the basic sweeper's order)."""
    params = _compose([f"+sweeps={preset}"], hydra=True).hydra.sweeper.params
    values = []
    for key, text in params.items():
        (o,) = OverridesParser.create().parse_overrides([f"{key}={text}"])
        values.append([f"{key}={v}" for v in o.sweep_string_iterator()])
    import itertools

    return [[f"+sweeps={preset}", *combo] for combo in itertools.product(*values)]


def test_gain_grid_is_one_group_of_54_runs_and_a_static_key_splits_groups(tmp_path):
    """README: `+sweeps=gain_grid` (9 jobs x 6 runs) is one engine call under the batching launcher."""
    from hydra_plugins.jilc_batched_launcher._batch import groups

    grid = _jobs(_sweep_jobs("gain_grid"), tmp_path)
    assert len(grid) == 9 and [j.exp.batch for j in grid] == [6] * 9
    (group,) = groups(grid)
    assert sum(j.exp.batch for j in group) == 54
    assert [len(g) for g in groups(grid, max_runs=24)] == [4, 4, 1]
    assert build_experiment(_compose(["grid=kp_lp"])).batch == 32 * 32 * 2  # README: 2048 runs in one job
    # a static key (dt, max_iterations, dtype) splits; gains, masses, disturbance scale do not
    mixed = _jobs([["sim.dt=0.01"], ["sim.dt=0.02"], ["sim.dt=0.01", "ilc.max_iterations=5"],
                   ["sim.dt=0.01", "sim.dtype=float32"], ["sim.dt=0.01", "gains.feedback_scale=2"],
                   ["sim.dt=0.01", "estimate.mass_scale=0.5", "disturbance.scale=0"]], tmp_path)
    assert [[j.num for j in g] for g in groups(mixed)] == [[0, 4, 5], [1], [2], [3]]


def test_a_groups_checkpoints_resume_each_job_to_its_uninterrupted_result(sweeps, tmp_path):
    """Each job's share of the group's loop state is a checkpoint of that job alone: an
    interrupted group resumes job by job to the results of the basic launcher."""
    from hydra_plugins.jilc_batched_launcher._batch import run_group
    from jilc.app.job import run_job
    from jilc.results import load

    basic, _, _ = sweeps["basic"]
    overrides = [[*SMALL, f"gains.learning_scale={s}", "estimate.mass_scale=1.0"] for s in (0.75, 1.25)]
    jobs = _jobs([[*o, "output.checkpoint_interval=0"] for o in overrides], tmp_path)
    run_group(jobs)  # leaves each job's checkpoint.npz (write_job would remove it)
    for job, o, ref in zip(jobs, overrides, ("1", "4")):  # the basic sweep's jobs of these configs
        with np.load(job.outdir / "checkpoint.npz") as z:
            assert int(z["next_k"]) == 3 and z["u"].shape[1] == job.exp.batch
        run_job(_compose([*o, "resume=true"]), job.outdir)  # resumes from the group's checkpoint
        a, b = load(job.outdir), load(basic / ref)
        assert a.runs == b.runs and not (job.outdir / "checkpoint.npz").exists()
        for key in b.arrays:
            assert a[key].tobytes() == b[key].tobytes(), key


def test_worker_environment_divides_the_cores_between_the_jobs():
    env = worker_environment(2, cores=16, xla_flags="--xla_dump_to=/tmp/x --xla_force_host_platform_device_count=16")
    assert env["XLA_FLAGS"] == ("--xla_dump_to=/tmp/x --xla_cpu_multi_thread_eigen=false "
                                "intra_op_parallelism_threads=8 --xla_force_host_platform_device_count=8")
    threads = ("JILC_HOST_DEVICES", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    assert {env[k] for k in threads} == {"8"}
    for n_jobs, cores, threads in [(-1, 16, 1), (-2, 16, 1), (3, 16, 5), (32, 16, 1), (1, 16, 16), (-4, 16, 1)]:
        assert worker_environment(n_jobs, cores=cores)["JILC_HOST_DEVICES"] == str(threads), (n_jobs, cores)


def test_processes_launcher_sets_up_each_worker_and_gives_the_basic_results(sweeps, tmp_path):
    basic, _, _ = sweeps["basic"]
    out = tmp_path / "processes"
    cfg = _compose(["hydra/launcher=processes"], hydra=True).hydra.launcher
    assert cfg.n_jobs == 2 and cfg.backend == "loky" and cfg._target_.endswith("JoblibLauncher")
    proc = _cli(["-m", *SMALL, "gains.learning_scale=0.75,1.25", "estimate.mass_scale=1.0", "hydra/launcher=processes",
                 f"hydra.sweep.dir={out}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    threads = worker_environment(2)["JILC_HOST_DEVICES"]
    for job, same in (("0", "1"), ("1", "4")):  # the basic sweep's jobs of the same configs
        _same_job_dir(out / job, basic / same)
        # the line of jilc.app.cli.setup_worker, which only a worker process runs
        (line,) = [ln for ln in (out / job / "jilc.log").read_text().splitlines() if "worker process" in ln]
        assert f": {threads} host devices, XLA_FLAGS=" in line and f"intra_op_parallelism_threads={threads}" in line
    assert (out / "sweep_summary.csv").is_file()


def test_slurm_launcher_config_composes_with_the_jax_setup_lines(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    proc = _cli(["hydra/launcher=slurm", "--cfg", "hydra"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    launcher = OmegaConf.create(proc.stdout).hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (launcher.timeout_min, launcher.cpus_per_task, launcher.mem_gb) == (60, 8, 16)  # README
    assert list(launcher.setup) == [
        "export JILC_HOST_DEVICES=$SLURM_CPUS_PER_TASK",
        'export XLA_FLAGS="$XLA_FLAGS --xla_force_host_platform_device_count=$SLURM_CPUS_PER_TASK"',
        "export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1"]


# A launcher config whose defaults name a plugin's config that is not installed (as
# slurm.yaml's submitit_slurm is without hydra-submitit-launcher).
BROKEN = "defaults:\n  - submitit_not_installed\n  - _self_\ntimeout_min: 5\n"


@pytest.mark.parametrize("case,message", [
    ("unknown option", "error: hydra/launcher: no option 'nonexistent'; expected one of ['basic', 'batched', "),
    ("unknown class", "error: hydra plugin: Unknown plugin class : 'hydra_plugins.missing.Launcher'"),
    ("plugin config missing",
     "error: In 'hydra/launcher/broken': Could not load 'hydra/launcher/submitit_not_installed'."),
])
def test_a_launcher_naming_a_missing_plugin_is_a_one_line_error_and_writes_nothing(tmp_path, case, message):
    sweep, conf = tmp_path / "sweep", tmp_path / "conf" / "hydra" / "launcher"
    conf.mkdir(parents=True)
    (conf / "broken.yaml").write_text(BROKEN)
    override = {"unknown option": ["hydra/launcher=nonexistent"],
                "unknown class": ["hydra.launcher._target_=hydra_plugins.missing.Launcher"],
                "plugin config missing": ["hydra/launcher=broken", f"hydra.searchpath=[file://{tmp_path / 'conf'}]"]}
    proc = _cli(["-m", *SMALL, "gains.learning_scale=0.75,1.25", *override[case], f"hydra.sweep.dir={sweep}"],
                cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert proc.stderr.startswith(message) and proc.stderr.count("\n") == 1
    assert not sweep.exists()


def test_a_group_interrupted_mid_run_resumes_each_job_to_its_uninterrupted_result(sweeps, tmp_path, monkeypatch):
    """A group stopped after its checkpoint of iteration 2 (of 3: trials still to run)
    resumes job by job to the basic launcher's results (floats to ROUNDING: the group's
    first trials ran in a batch of 4 runs on 2 devices, compiled apart)."""
    import jilc.app.checkpoint as ckpt
    from hydra_plugins.jilc_batched_launcher._batch import run_group
    from jilc.app.job import run_job
    from jilc.results import load

    save, saved = ckpt.save, []

    def save_then_stop(path, state, fp):
        save(path, state, fp)
        if int(state["next_k"]) == 2:
            saved.append(path)
            if len(saved) == 2:  # both jobs' shares saved: a kill now leaves what is on disk
                raise KeyboardInterrupt

    monkeypatch.setattr(ckpt, "save", save_then_stop)
    basic, _, _ = sweeps["basic"]
    overrides = [[*SMALL, f"gains.learning_scale={s}", "estimate.mass_scale=1.0"] for s in (0.75, 1.25)]
    jobs = _jobs([[*o, "output.checkpoint_interval=0"] for o in overrides], tmp_path)
    with pytest.raises(KeyboardInterrupt):
        run_group(jobs)
    monkeypatch.setattr(ckpt, "save", save)
    for job, o, ref in zip(jobs, overrides, ("1", "4")):
        with np.load(job.outdir / "checkpoint.npz") as z:
            assert int(z["next_k"]) == 2  # mid-run: iteration 2 is still to run
        run_job(_compose([*o, "resume=true"]), job.outdir)
        a, b = load(job.outdir), load(basic / ref)
        assert [r["iterations"] for r in a.runs] == [r["iterations"] for r in b.runs]
        assert not (job.outdir / "checkpoint.npz").exists()
        for key in b.arrays:
            if b[key].dtype.kind == "f":
                np.testing.assert_allclose(a[key], b[key], rtol=ROUNDING, atol=1e-14, err_msg=key)
            else:
                assert a[key].tobytes() == b[key].tobytes(), key
