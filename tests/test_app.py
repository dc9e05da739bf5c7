"""The Hydra app: every config group composes, the main job and every sweep preset run
(coarse) into tmp dirs, the files follow their schema, the notebook executes."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import jilc
from jilc.app import CONFIG_DIR, ROOT, ConfigError, build_experiment, run_job

COARSE = ["sim.dt=0.05", "ilc.max_iterations=3", "output.progress=false", "output.rho=false"]
PNG = b"\x89PNG\r\n\x1a\n"


def _compose(overrides=()):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def _options(group):
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


GROUPS = ["robot", "estimate", "gains", "algorithm", "disturbance", "sim", "ilc", "output", "grid"]


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in _options(g)])
def test_every_config_group_option_composes_and_builds(group, option):
    cfg = _compose([f"{group}={option}"])
    exp = build_experiment(cfg)
    assert len(exp.algorithms) == exp.gains.Kp.shape[0] > 0


def test_default_config_is_the_paper_experiment():
    cfg = _compose()
    exp = build_experiment(cfg)
    assert exp.algorithms == ("bea", "co") * 3
    assert exp.gain_sets == ("set1", "set1", "set2", "set2", "set3", "set3")
    np.testing.assert_array_equal(exp.gains.Kp[4], np.diag([100.0, 120.0, 130.0]))
    assert exp.kwargs["dt"] == 1e-3 and exp.kwargs["eps"] == 0.3 and exp.kwargs["mu"] == 0.005
    assert exp.kwargs["max_iterations"] == 100 and exp.kwargs["disturbance_scale"] == 1.0
    np.testing.assert_allclose(exp.estimate.masses, 1.9282 * np.array([0.15, 0.5, 0.35]))
    assert _compose(["+experiment=paper"]) == cfg


def test_custom_gains_from_the_command_line():
    cfg = _compose(["gains.custom.Kp=[100,120,130]", "gain_sets=[set2]"])
    exp = build_experiment(cfg)
    assert exp.gain_sets == ("set2", "set2", "custom", "custom")
    np.testing.assert_array_equal(exp.gains.Kp[2], np.diag([100.0, 120.0, 130.0]))
    np.testing.assert_array_equal(exp.gains.Lp[2], np.diag([100.0, 100.0, 100.0]))  # set1's


@pytest.mark.parametrize("override,key", [
    ("sim.dt=-1", "sim.dt"), ("ilc.eps=0", "ilc.eps"), ("robot.radius=0", "robot.radius"),
    ("gain_sets=[set7]", "gain_sets"), ("algorithms=[pid]", "algorithms"),
    ("gains.custom.Kp=[1,2]", "gains.custom.Kp"), ("ilc.max_iterations=0", "ilc.max_iterations"),
    ("+ilc.bounds.q_min=[1,1,1]", "ilc.bounds"), ("sim.dtype=float16", "sim.dtype"),
])
def test_bad_values_raise_a_config_error_naming_the_key(override, key):
    if override.startswith("+ilc.bounds"):
        cfg = _compose()
        cfg["ilc"]["bounds"] = {"q_min": [1, 1, 1], "q_max": [0, 0, 0]}
    else:
        cfg = _compose([override])
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        build_experiment(cfg)


def _check_run_dir(run_dir: Path, runs: int, figures=True):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary) >= {"rho", "config", "runs"}
    assert len(summary["runs"]) == runs
    for r in summary["runs"]:
        assert set(r) >= {"algorithm", "gain_set", "gains", "converged", "diverged", "iterations",
                          "cut_trials", "stop_times", "stop_joints", "max_error_norm", "final_max_abs_error"}
        assert r["algorithm"] in ("bea", "co", "ilc")
        assert len(r["stop_times"]) == len(r["stop_joints"]) == len(r["max_error_norm"]) == r["iterations"] + 1
        assert len(r["final_max_abs_error"]) == 3
        assert all(j is None or 0 <= j < 3 for j in r["stop_joints"])
    rows = list(csv.DictReader((run_dir / "summary.csv").open()))
    assert len(rows) == runs and rows[0]["algorithm"] == summary["runs"][0]["algorithm"]
    data = jilc.load(run_dir)
    B = runs
    assert data["u"].shape[0] == B and data["q"].shape == data["u"].shape
    assert data["stop_time"].shape[0] == B and data["max_abs_error"].shape[2] == 3
    if figures:
        pngs = sorted(run_dir.glob("*.png"))
        assert pngs, "no figures written"
        for png in pngs:
            assert png.stat().st_size > 1000 and png.read_bytes()[:8] == PNG
    return summary


def test_main_job_coarse_in_process(tmp_path, capsys):
    cfg = _compose(COARSE)
    run_job(cfg, tmp_path)
    summary = _check_run_dir(tmp_path, 6)
    out = capsys.readouterr().out
    assert "paper" in out and "set3" in out and "final max |e_i|" in out
    names = {p.name for p in tmp_path.glob("*.png")}
    assert {"final_tracking.png", "error_norm.png", "iteration_duration.png", "stop_joints.png"} <= names
    assert summary["runs"][0]["paper_iterations"] == 19


def test_in_process_grid_writes_heatmap_and_grid_csv(tmp_path):
    cfg = _compose(COARSE + ["grid=kp_lp", "grid.x.num=3", "grid.y.num=2"])
    run_job(cfg, tmp_path)
    _check_run_dir(tmp_path, 2 * 3 * 2)
    rows = list(csv.DictReader((tmp_path / "grid.csv").open()))
    assert len(rows) == 12 and {r["algorithm"] for r in rows} == {"bea", "co"}
    assert (tmp_path / "grid_iterations.png").read_bytes()[:8] == PNG


def _cli(args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "jilc", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_cli_main_job_from_another_directory(tmp_path):
    run_dir = tmp_path / "run"
    proc = _cli(COARSE + ["gain_sets=[set1]", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _check_run_dir(run_dir, 2)


def test_cli_bad_value_exits_2_with_one_line(tmp_path):
    proc = _cli(["ilc.eps=-1", f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path)
    assert proc.returncode == 2
    assert "ilc.eps" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "run" / "summary.json").exists()


# Command-line sweeps take precedence over a preset's sweeper params: each preset
# runs with its own keys swept over fewer, coarser values.
SWEEP_SMOKE = {
    "paper": ["sim.dt=0.05"],
    "dt_study": ["sim.dt=0.1,0.05"],
    "gain_grid": ["sim.dt=0.05", "gains.feedback_scale=1.0", "gains.learning_scale=0.5,1.0"],
    "robustness": ["sim.dt=0.05", "estimate.mass_scale=[1.0,1.0,1.0]", "disturbance.scale=0.0,1.0"],
}


@pytest.mark.parametrize("preset", sorted(p.stem for p in (ROOT / "sweeps").glob("*.yaml")))
def test_every_sweep_preset_runs_coarse_and_aggregates(preset, tmp_path):
    sweep_dir = tmp_path / "multi"
    coarse = [a for a in COARSE if not a.startswith("sim.dt")]
    args = ["-m", f"+sweeps={preset}", *coarse, "output.figures=false", "ilc.max_iterations=2",
            f"hydra.sweep.dir={sweep_dir}", *SWEEP_SMOKE[preset]]
    if preset != "paper":
        args.append("gain_sets=[set1]")
    proc = _cli(args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p for p in sweep_dir.iterdir() if p.is_dir() and (p / "summary.json").exists())
    expected = {"paper": 3, "dt_study": 2, "gain_grid": 2, "robustness": 2}[preset]
    assert len(jobs) == expected
    rows = list(csv.DictReader((sweep_dir / "sweep_summary.csv").open()))
    assert len(rows) == sum(len(json.loads((j / "summary.json").read_text())["runs"]) for j in jobs)
    assert {"job", "algorithm", "iterations", "converged", "dt"} <= set(rows[0])
    # the report rebuilds the tables and figures from the multirun directory
    rep = subprocess.run([sys.executable, "-m", "jilc.report", str(sweep_dir)], capture_output=True,
                         text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr[-2000:]
    assert rep.stdout.count("== ") == expected
    assert all((j / "error_norm.png").read_bytes()[:8] == PNG for j in jobs)


def test_report_on_a_missing_directory_is_a_clean_error(tmp_path):
    rep = subprocess.run([sys.executable, "-m", "jilc.report", str(tmp_path)], capture_output=True,
                         text=True, timeout=120)
    assert rep.returncode == 2 and "summary.json" in rep.stderr and "Traceback" not in rep.stderr


def test_notebook_executes(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "notebooks" / "explore.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]


# --- reliability: NaN in the config, failed sweep jobs, SIGTERM and resume ------------


def test_a_grid_too_large_for_memory_is_refused_before_it_is_built():
    cfg = _compose(["grid=kp_lp", "grid.x.num=100000", "grid.y.num=100000"])
    with pytest.raises(ConfigError, match=r"grid: batch: .* GiB of memory, .* GiB are available"):
        build_experiment(cfg)


def test_nan_anywhere_in_the_config_is_a_config_error():
    cfg = _compose(["robot.gravity=[0,0,nan]"])
    with pytest.raises(ConfigError, match=r"robot\.gravity\[2\]: NaN or inf"):
        build_experiment(cfg)


def test_a_failed_sweep_job_does_not_stop_the_sweep_or_its_aggregation(tmp_path):
    sweep_dir = tmp_path / "multi"
    proc = _cli(["-m", *COARSE, "output.figures=false", "gain_sets=[set1]", "ilc.eps=0.3,-1",
                 f"hydra.sweep.dir={sweep_dir}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = list(csv.DictReader((sweep_dir / "sweep_summary.csv").open()))
    assert {r["status"] for r in rows} == {"ok", "failed"}
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 1 and "ilc.eps" in failed[0]["error"]
    # rerunning the same multirun with resume=true skips the job whose results are complete
    done = next(p for p in sweep_dir.iterdir() if (p / "summary.json").exists())
    before = (done / "summary.json").stat().st_mtime_ns
    again = _cli(["-m", *COARSE, "output.figures=false", "gain_sets=[set1]", "ilc.eps=0.3,-1",
                  f"hydra.sweep.dir={sweep_dir}", "resume=true"], cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("complete, skipped") == 1
    assert (done / "summary.json").stat().st_mtime_ns == before


def _slow_job(run_dir):
    # about 15 trials of 6 runs at dt = 5e-3: long enough to interrupt mid-way
    return ["sim.dt=5e-3", "ilc.max_iterations=15", "ilc.mu=1e-6", "output.figures=false",
            "output.rho=false", "output.progress=false", f"hydra.run.dir={run_dir}"]


def test_sigterm_leaves_complete_files_and_resume_equals_uninterrupted(tmp_path):
    import signal
    import time

    run_dir = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "jilc", *_slow_job(run_dir)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ckpt = run_dir / "checkpoint.npz"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            with np.load(ckpt) as z:
                if int(z["next_k"]) >= 3:
                    break
        time.sleep(0.2)
    assert proc.poll() is None, "the job ended before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "resume=true" in err and "Traceback" not in err
    # complete files or none: no result files, no temporaries, a loadable checkpoint
    assert not (run_dir / "summary.json").exists()
    assert not list(run_dir.glob(".*.tmp"))
    with np.load(ckpt) as z:
        k_stop = int(z["next_k"])
        assert z["u"].shape[1] == 6 and k_stop >= 3
    # resume and compare with an uninterrupted run of the same config
    again = _cli([*_slow_job(run_dir), "resume=true"], cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming" in again.stderr + again.stdout
    ref_dir = tmp_path / "ref"
    ref = _cli(_slow_job(ref_dir), cwd=tmp_path)
    assert ref.returncode == 0, ref.stderr[-2000:]
    a, b = jilc.load(run_dir), jilc.load(ref_dir)
    assert a.runs == b.runs
    for key in ("u", "q", "max_abs_error", "stop_time", "traj"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert not ckpt.exists()  # removed once the results are complete
    # a rerun with resume=true skips the complete job
    skip = _cli([*_slow_job(run_dir), "resume=true"], cwd=tmp_path)
    assert skip.returncode == 0 and "complete, skipped" in skip.stdout
