"""The Hydra app: config options checked for their effect, errors are the engine's named by
key, the files follow their schema and are written atomically (summary.json last, umask
permissions), sweeps aggregate and record failures, signals stop cleanly and resume
bit for bit, --help is jilc's."""

import csv
import inspect
import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

import jilc
import jilc.plots
from jilc.app import CONFIG_DIR, ROOT, SWEEPS_DIR, ConfigError, build_experiment, format_table, run_job
from jilc.app.schema import typed_config
from jilc.engine.gains import PAPER_GAINS
from jilc.model.calibrated import CALIBRATED, FIRST_GUESS
from jilc.model.robot import PAPER_MASSES
from jilc.results import atomic_write_text, load, run_records, save_run, table_rows

COARSE = ["sim.dt=0.05", "ilc.max_iterations=3", "output.progress=false", "output.rho=false"]
PNG = b"\x89PNG\r\n\x1a\n"
GROUPS = ["robot", "estimate", "gains", "algorithm", "disturbance", "sim", "ilc", "output", "grid"]


def _compose(overrides=(), hydra=False):
    """The config of ``python -m jilc OVERRIDES`` (with sweeps/ on the search path, as the CLI has)."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"],
                      return_hydra_config=hydra)
    return cfg if hydra else OmegaConf.to_container(cfg, resolve=True)


def _options(group):
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def _leaves(node, prefix=""):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, f"{prefix}.{k}" if prefix else k)
    else:
        yield prefix, node


_ABSENT = object()


def _get(cfg, dotted):
    for part in dotted.split("."):
        cfg = cfg[part] if isinstance(cfg, dict) and part in cfg else _ABSENT
    return cfg


# --- config: every option composes, each has its effect, every default is stated once ----------


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in _options(g)])
def test_every_config_group_option_composes_and_builds(group, option):
    exp = build_experiment(_compose([f"{group}={option}"]))
    assert exp.batch == exp.gains.Kp.shape[0] > 0


def test_defaults_are_pythons_and_no_yaml_restates_one():
    cfg = _compose()
    run_defaults = {k: p.default for k, p in inspect.signature(jilc.run_ilc).parameters.items()}
    for key, arg in [("sim.dt", "dt"), ("sim.substeps", "substeps"), ("sim.T", "T"), ("sim.dtype", "dtype"),
                     ("ilc.eps", "eps"), ("ilc.mu", "mu"), ("ilc.max_iterations", "max_iterations"),
                     ("ilc.bounds", "bounds"), ("ilc.divergence_guard", "divergence_guard")]:
        assert _get(cfg, key) == run_defaults[arg], key
    # the model's unknowns: the calibrated variant (jilc.model.calibrated)
    for key, name in [("robot.radius", "radius"), ("estimate.radius", "radius"),
                      ("disturbance.scale", "disturbance_scale"), ("disturbance.placement", "disturbance_placement"),
                      ("ilc.co_margin", "co_margin")]:
        assert _get(cfg, key) == CALIBRATED[name], key
    for name in ("mass_scale", "com_scale", "inertia_scale"):
        assert cfg["estimate"][name] == list(CALIBRATED[name]), name
    assert cfg["gains"]["sets"] == {s: {f: list(v) for f, v in g.items()} for s, g in PAPER_GAINS.items()}
    assert cfg["gain_sets"] == list(PAPER_GAINS) and cfg["algorithms"] == ["bea", "co"]
    assert cfg["robot"]["masses"] == list(PAPER_MASSES)
    assert cfg == typed_config({}) == _compose(["+experiment=paper"])
    exp = build_experiment(cfg)
    assert exp.algorithms == ("bea", "co") * 3 and exp.gain_sets == ("set1", "set1", "set2", "set2", "set3", "set3")
    np.testing.assert_array_equal(exp.gains.Kp[4], np.diag(PAPER_GAINS["set3"]["Kp"]))
    # each default is in one place: no file of conf/ or sweeps/ sets a key to its default
    for path in sorted(CONFIG_DIR.rglob("*.yaml")) + sorted(SWEEPS_DIR.glob("*.yaml")):
        rel = path.relative_to(CONFIG_DIR).parts if CONFIG_DIR in path.parents else ("sweeps",)
        if rel[0] in ("hydra", "config.yaml"):
            continue
        glob = "@package _global_" in path.read_text()
        node = OmegaConf.to_container(OmegaConf.load(path)) or {}
        for key, value in _leaves(node, "" if glob or rel[0] == "sweeps" else rel[0]):
            if not key.startswith(("hydra", "defaults")):
                assert _get(cfg, key) != value, f"{path} restates the default {key} = {value!r}"


def test_estimate_exact_gives_ahat_equal_a():
    for extra in ([], ["robot.radius=0.05", "robot.masses=[0.2,0.4,0.3]"]):
        exp = build_experiment(_compose(["estimate=exact", *extra]))
        for f, a, b in zip(jilc.Robot._fields, exp.robot, exp.estimate):
            np.testing.assert_array_equal(a, b, err_msg=f)
    paper = build_experiment(_compose())
    np.testing.assert_allclose(paper.estimate.masses, np.asarray(CALIBRATED["mass_scale"]) * paper.robot.masses,
                               rtol=1e-15)


def test_first_guess_preset_is_the_python_functions_default_model():
    exp = build_experiment(_compose(["+experiment=first_guess"]))
    for f, a, b in zip(jilc.Robot._fields, exp.robot, jilc.paper_robot(FIRST_GUESS["radius"])):
        np.testing.assert_array_equal(a, b, err_msg=f)
    for f, a, b in zip(jilc.Robot._fields, exp.estimate, jilc.paper_estimate()):
        np.testing.assert_array_equal(a, b, err_msg=f)
    run_defaults = {k: p.default for k, p in inspect.signature(jilc.run_ilc).parameters.items()}
    for arg in ("co_margin", "disturbance_placement", "disturbance_scale"):
        assert exp.kwargs[arg] == run_defaults[arg] == FIRST_GUESS[arg], arg


def test_disturbance_off_and_algorithm_all_take_effect():
    assert build_experiment(_compose()).kwargs["disturbance_scale"] == CALIBRATED["disturbance_scale"]
    assert build_experiment(_compose(["disturbance=off"])).kwargs["disturbance_scale"] == 0.0
    exp = build_experiment(_compose(["algorithm=all"]))
    assert exp.algorithms == ("bea", "co", "ilc") * 3
    assert exp.gain_sets == tuple(s for s in PAPER_GAINS for _ in range(3))


def test_custom_gains_from_the_command_line():
    exp = build_experiment(_compose(["gains.custom.Kp=[100,120,130]", "gain_sets=[set2]"]))
    assert exp.gain_sets == ("set2", "set2", "custom", "custom")
    np.testing.assert_array_equal(exp.gains.Kp[2], np.diag([100.0, 120.0, 130.0]))
    np.testing.assert_array_equal(exp.gains.Lp[2], np.diag(PAPER_GAINS["set1"]["Lp"]))  # set1's


def _values(key, text):
    (override,) = OverridesParser.create().parse_overrides([f"{key}={text}"])
    return list(override.sweep_string_iterator())


# What each swept key must change in the Experiment (a new preset key needs an entry here).
SWEPT_EFFECT = {
    "sim.dt": lambda e, v: e.kwargs["dt"] == float(v),
    "gain_sets": lambda e, v: set(e.gain_sets) == set(v.strip("[]").split(",")),
    "gains.feedback_scale": lambda e, v: np.allclose(e.gains.Kv[0], float(v) * np.diag(PAPER_GAINS["set1"]["Kv"])),
    "gains.learning_scale": lambda e, v: np.allclose(e.gains.Lv[0], float(v) * np.diag(PAPER_GAINS["set1"]["Lv"])),
    "estimate.mass_scale": lambda e, v: np.allclose(e.estimate.masses, float(v) * e.robot.masses, rtol=1e-15),
    "disturbance.scale": lambda e, v: e.kwargs["disturbance_scale"] == float(v),
}


@pytest.mark.parametrize("preset", sorted(p.stem for p in SWEEPS_DIR.glob("*.yaml")))
def test_every_sweep_preset_sweeps_what_it_says(preset):
    params = _compose([f"+sweeps={preset}"], hydra=True).hydra.sweeper.params
    assert params, preset
    for key, text in params.items():
        values = _values(key, text)
        assert len(values) >= 2, (preset, key)
        for v in values:  # each job's config, as Hydra's sweeper composes it
            exp = build_experiment(_compose([f"+sweeps={preset}", f"{key}={v}"]))
            assert SWEPT_EFFECT[key](exp, v), (preset, key, v)


def _run(e, **kw):
    """run_ilc on the default experiment's batch with some arguments replaced."""
    args = {**e.kwargs, **kw}
    if args.get("bounds") is not None:  # a given box replaces the default box's margin
        args["co_margin"] = None
    return jilc.run_ilc(e.robot, e.estimate, args.pop("gains", e.gains), args.pop("algorithm", list(e.algorithms)),
                        **args)


def _set2_kp(e, kp):
    Kp = e.gains.Kp.copy()
    Kp[2:4] = np.diag(kp)
    return e.gains._replace(Kp=Kp)


NAN = math.nan
# (override, key, the same value through the Python API, which must fail with the same message)
ENGINE_CASES = [
    ("ilc.eps=-1", "ilc.eps", lambda e: _run(e, eps=-1.0)),
    ("ilc.mu=0", "ilc.mu", lambda e: _run(e, mu=0.0)),
    ("ilc.max_iterations=0", "ilc.max_iterations", lambda e: _run(e, max_iterations=0)),
    ("ilc.divergence_guard=0", "ilc.divergence_guard", lambda e: _run(e, divergence_guard=0.0)),
    ("ilc.bounds={q_min:[1,1,1],q_max:[0,0,0]}", "ilc.bounds",
     lambda e: _run(e, bounds=(np.ones(3), np.zeros(3)))),
    ("ilc.bounds={q_min:[-5,-5],q_max:[5,5]}", "ilc.bounds.q_min",
     lambda e: _run(e, bounds=(-5 * np.ones(2), 5 * np.ones(2)))),
    ("sim.dt=-1", "sim.dt", lambda e: _run(e, dt=-1.0)),
    ("sim.dt=100", "sim.dt", lambda e: _run(e, dt=100.0)),
    ("sim.T=nan", "sim.T", lambda e: _run(e, T=NAN)),
    ("sim.substeps=0", "sim.substeps", lambda e: _run(e, substeps=0)),
    ("sim.dtype=float16", "sim.dtype", lambda e: _run(e, dtype="float16")),
    ("disturbance.scale=-1", "disturbance.scale", lambda e: _run(e, disturbance_scale=-1.0)),
    ("disturbance.scale=nan", "disturbance.scale", lambda e: _run(e, disturbance_scale=NAN)),
    ("algorithms=[pid]", "algorithms", lambda e: _run(e, algorithm=["pid"] * 3)),
    ("robot.radius=0", "robot.radius", lambda e: jilc.paper_robot(0.0)),
    ("robot.masses=[0.15,-0.5,0.35]", "robot.masses[1]", lambda e: jilc.paper_robot(masses=(0.15, -0.5, 0.35))),
    ("robot.gravity=[0,0,nan]", "robot.gravity", lambda e: jilc.paper_robot(gravity=(0.0, 0.0, NAN))),
    ("estimate.radius=-1", "estimate.radius", lambda e: jilc.paper_estimate(-1.0)),
    ("gains.sets.set2.Kp=[1,-2,3]", "gains.sets.set2.Kp", lambda e: _run(e, gains=_set2_kp(e, [1.0, -2.0, 3.0]))),
    ("gains.feedback_scale=-1", "gains.feedback_scale",
     lambda e: _run(e, gains=e.gains._replace(Kp=-e.gains.Kp, Kv=-e.gains.Kv))),
]
APP_CASES = [  # parsing: which gain sets, list lengths, types, the grid's own keys
    ("gain_sets=[set7]", "gain_sets"), ("gain_sets=[]", "gain_sets"), ("gains.custom.Kp=[1,2]", "gains.custom.Kp"),
    ("robot.masses=[1,2]", "robot.masses"), ("estimate.mass_scale=[0,1,1]", "estimate.mass_scale[0]"),
    ("grid=kp_lp grid.x.num=0", "grid.x.num"), ("grid=kp_lp grid.x.start=-10", "grid.x"),
    ("grid=kp_lp grid.y.name=Kp", "grid.y.name"),
]


@pytest.mark.parametrize("override,key,api", ENGINE_CASES, ids=[c[0] for c in ENGINE_CASES])
def test_bad_values_get_the_engines_error_named_by_the_key(override, key, api):
    """One source of range checks: the app's message is the engine's, re-keyed."""
    with pytest.raises(ValueError) as engine:
        api(build_experiment(_compose()))
    with pytest.raises(ConfigError) as app:
        build_experiment(_compose([override]))
    name, message = str(engine.value).split(": ", 1)
    assert str(app.value) == f"{key}: {message}" and "\n" not in str(app.value)


@pytest.mark.parametrize("overrides,key", APP_CASES, ids=[c[0] for c in APP_CASES])
def test_bad_config_values_raise_a_one_line_config_error_naming_the_key(overrides, key):
    with pytest.raises(ConfigError) as err:
        build_experiment(_compose(overrides.split()))
    assert str(err.value).startswith(f"{key}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("key,value", [("sim.dt", "abc"), ("robot.masses", "heavy"), ("ilc.max_iterations", 2.5),
                                       ("gains.sets.set1.Kp", ["a", "b", "c"]), ("ilc.bounds", [1, 2])])
def test_a_value_of_the_wrong_type_in_a_plain_dict_names_its_key(key, value):
    cfg = _compose()
    *path, last = key.split(".")
    node = cfg
    for part in path:
        node = node[part]
    node[last] = value
    with pytest.raises(ConfigError, match=rf"^{key.replace('.', '[.]')}: "):
        build_experiment(cfg)


def test_a_grid_too_large_for_memory_is_refused_before_it_is_built():
    cfg = _compose(["grid=kp_lp", "grid.x.num=100000", "grid.y.num=100000"])
    with pytest.raises(ConfigError, match=r"grid: batch: .* GiB of memory, .* GiB are available"):
        build_experiment(cfg)


# --- run directories: schema, one row schema for every table, write order, permissions --------


def _check_run_dir(run_dir, runs, n=3):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary) >= {"rho", "config", "runs", "diverged_runs"} and len(summary["runs"]) == runs
    for r in summary["runs"]:
        assert set(r) >= {"algorithm", "gain_set", "gains", "converged", "diverged", "iterations", "paper_iterations",
                          "cut_trials", "stop_times", "stop_joints", "max_error_norm", "final_max_abs_error",
                          "eps", "mu", "disturbance_scale"}
        assert len(r["stop_times"]) == len(r["stop_joints"]) == len(r["max_error_norm"]) == r["iterations"] + 1
        assert len(r["final_max_abs_error"]) == n and all(j is None or 0 <= j < n for j in r["stop_joints"])
    with (run_dir / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    expected = table_rows(summary["runs"])
    assert [list(r) for r in rows] == [list(r) for r in expected]  # the one row schema
    assert [{k: str("" if v is None else v) for k, v in r.items()} for r in expected] == rows
    data = load(run_dir)
    assert data["u"].shape[0] == runs and data["q"].shape == data["u"].shape and data["q_d"].shape[-1] == n
    assert data.table() == expected
    return summary


@pytest.mark.slow
def test_main_job_in_process_writes_summary_json_last_with_umask_permissions(tmp_path, capsys, monkeypatch):
    renames = []
    replace = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: (renames.append(os.path.basename(dst)), replace(src, dst)))
    old = os.umask(0o022)
    try:
        run_job(_compose([*COARSE, "gain_sets=[set1]"]), tmp_path)
    finally:
        os.umask(old)
    summary = _check_run_dir(tmp_path, 2)
    assert renames[-1] == "summary.json" and renames.count("summary.json") == 1
    written = {p.name for p in tmp_path.iterdir()}
    assert written == set(renames) - {"checkpoint.npz"}  # every file by a rename; the checkpoint removed
    assert {"histories.npz", "summary.csv", "final_tracking.png", "error_norm.png", "iteration_duration.png",
            "stop_joints.png", "trajectories_0.png", "trajectories_1.png"} <= written
    for p in tmp_path.iterdir():
        assert p.stat().st_mode & 0o777 == 0o644, p.name
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG
    out = capsys.readouterr().out
    assert out.startswith(format_table(summary["runs"]))
    assert summary["runs"][0]["paper_iterations"] == 19 and summary["diverged_runs"] == []


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_get_the_permissions_of_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "x")
        atomic_write_text(path, "y")  # replacing a file too
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode and path.read_text() == "y"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


@pytest.mark.slow
def test_a_diverging_run_is_listed_and_has_no_nan(tmp_path):
    cfg = _compose(["sim.dt=0.02", "ilc.max_iterations=4", "algorithms=[ilc]", "gain_sets=[set1]",
                    "gains.custom.Lp=[3000,3000,3000]", "output.figures=false", "output.progress=false",
                    "output.rho=false"])
    summary = run_job(cfg, tmp_path)
    assert summary["diverged_runs"] == [1]
    ok, div = summary["runs"]
    assert not ok["diverged"] and ok["iterations"] == 3 and div["diverged"] and not div["converged"]
    for r in (ok, div):
        for key in ("stop_times", "max_error_norm", "final_max_abs_error"):
            assert all(v is not None and math.isfinite(v) for v in r[key]), (key, r[key])
    assert "nan" not in (tmp_path / "summary.csv").read_text().lower()
    h = load(tmp_path).arrays
    assert np.isfinite(h["u"]).all() and np.isfinite(h["q"]).all()
    assert np.isfinite(h["max_abs_error"][1, : div["iterations"] + 1]).all()


@pytest.mark.slow
def test_in_process_grid_writes_grid_csv_and_the_arrays_of_its_heatmap(tmp_path):
    run_job(_compose(COARSE + ["grid=kp_lp", "grid.x.num=3", "grid.y.num=2", "output.figures=false"]), tmp_path)
    summary = _check_run_dir(tmp_path, 2 * 3 * 2)
    with (tmp_path / "grid.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["Kp", "Lp", *table_rows(summary["runs"])[0]]
    assert sorted({float(r["Kp"]) for r in rows}) == [40.0, 120.0, 200.0] and len(rows) == 12
    assert [r["algorithm"] for r in rows] == ["bea"] * 6 + ["co"] * 6
    h = load(tmp_path).arrays
    assert [float(r["Kp"]) for r in rows] == h["grid_x"].tolist() and str(h["grid_y_name"]) == "Lp"
    assert jilc.plots.plot_grid_heatmap(h, tmp_path / "grid.png").read_bytes()[:8] == PNG


def _half_reference(t):
    q, qd, qdd = jilc.desired(t)
    return 0.5 * q, 0.5 * qd, 0.5 * qdd


@pytest.mark.slow
def test_a_job_stores_its_own_reference_as_q_d(tmp_path, monkeypatch):
    monkeypatch.setattr("jilc.app.experiment.desired", _half_reference)  # the job's reference
    cfg = _compose(["sim.dt=0.1", "ilc.max_iterations=1", "algorithms=[bea]", "gain_sets=[set1]",
                    "output.figures=false", "output.progress=false", "output.rho=false"])
    run_job(cfg, tmp_path)
    h = load(tmp_path).arrays
    np.testing.assert_allclose(h["q_d"], np.asarray(_half_reference(h["t"])[0]), rtol=1e-15)
    assert not np.allclose(h["q_d"], np.asarray(jilc.desired(h["t"])[0]))


def _synthetic_result(n=4, B=2, K=3):
    """An IlcResult of n joints without an engine run (run 0: the paper's set1 when n = 3)."""
    eye = np.broadcast_to(np.eye(n), (B, n, n))
    gains = jilc.Gains(*[eye * v for v in (120.0, 60.0, 100.0, 20.0)])
    f = np.full
    return jilc.IlcResult(
        algorithm=("bea", "co"), iterations=np.array([2, 1]), trials=np.array([3, 2]),
        converged=np.array([True, False]), diverged=np.array([False, False]),
        stop_time=f((B, K), 1.0), cut=np.array([[True, False, False], [True, True, False]]),
        stop_joint=f((B, K), -1), max_abs_error=np.arange(B * K * n, dtype=float).reshape(B, K, n),
        error_norm_max=f((B, K), 0.1), u=np.zeros((B, 5, n)), q=np.zeros((B, 5, n)), t=np.linspace(0, 1, 5),
        excursion={"cylinder_excess": f((B, K), 0.5), "cylinder_time": f((B, K), 0.25),
                   "cylinder_joint": np.array([[0, 2, -1], [-1, -1, -1]]), "box_excess": f((B, K), 0.0),
                   "box_time": f((B, K), 0.0), "box_joint": f((B, K), -1).astype(int)},
        placement=("torque", "acceleration"),
        traj=None, traj_t=None, gains=gains, eps=f(B, 0.3), mu=f(B, 0.005), q_min=-np.ones((B, n)),
        q_max=np.ones((B, n)), disturbance_scale=f(B, 1.0), dt=0.25, substeps=1, wall_time=0.0)


def test_one_row_schema_for_any_joint_count():
    rows = _synthetic_result(n=4).table()
    assert list(rows[0]) == ["run", "algorithm", "gain_set", "converged", "diverged", "iterations",
                             "paper_iterations", "cut_trials", "final_e1", "final_e2", "final_e3", "final_e4",
                             "eps", "mu", "disturbance_scale", "cylinder_excess", "cylinder_time",
                             "cylinder_joint", "box_excess", "box_time", "box_joint"]
    # the worst excursion: trial 0 (first of the largest), joint 1 (1-based); never outside: empty
    assert [rows[0]["cylinder_joint"], rows[1]["cylinder_joint"], rows[0]["box_joint"]] == [1, None, None]
    assert rows[0]["cylinder_excess"] == 0.5 and rows[1]["cylinder_excess"] == 0.0
    assert [r["final_e4"] for r in rows] == [11.0, 19.0] and [r["cut_trials"] for r in rows] == [1, 2]
    assert rows[0]["gain_set"] == "custom" and rows[0]["paper_iterations"] is None
    assert format_table(run_records(_synthetic_result(n=4))).splitlines()[2].endswith(
        "(8.00e+00, 9.00e+00, 1.00e+01, 1.10e+01)")
    three = _synthetic_result(n=3).table()  # gains equal to the paper's set1 are recognised
    assert [(r["gain_set"], r["paper_iterations"]) for r in three] == [("set1", 19), ("set1", 13)]
    assert three == table_rows(run_records(_synthetic_result(n=3), ["set1", "set1"]))


def test_save_run_stores_the_given_reference(tmp_path):
    res = _synthetic_result(n=3)
    save_run(tmp_path, res, rho=math.nan, config={}, reference=_half_reference)
    np.testing.assert_allclose(load(tmp_path)["q_d"], np.asarray(_half_reference(res.t)[0]), rtol=1e-15)


# --- the CLI: --help, one-line errors, any working directory, sweeps, signals ------------------


def _cli(args, cwd, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-m", "jilc", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600, **kw)


@pytest.mark.slow
def test_help_is_jilcs_and_names_commands_groups_and_sweep_presets(tmp_path):
    proc = _cli(["--help"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout
    assert text.startswith("jilc: ") and "powered by Hydra" not in text
    for command in ("python -m jilc -m +sweeps=NAME", "python -m jilc grid=kp_lp", "python -m jilc.report DIR",
                    "resume=true"):
        assert command in text, command
    for preset in sorted(p.stem for p in SWEEPS_DIR.glob("*.yaml")):
        assert f"\n  {preset} " in text, preset
    assert "disturbance.scale = 0.0,1.0,2.0" in text  # a preset's swept values
    for group in GROUPS:
        assert f"\n{group}: {', '.join(_options(group))}\n" in text, group
    assert "eps: 0.3" in text  # the composed config, defaults included


@pytest.mark.slow
@pytest.mark.parametrize("override,key", [("ilc.eps=-1", "ilc.eps"), ("sim.dt=abc", "sim.dt")])
def test_cli_bad_value_exits_2_with_one_line_before_the_engine_runs(tmp_path, override, key):
    proc = _cli([override, f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"error: {key}: ")
    if key == "ilc.eps":  # the engine's own message, re-keyed
        with pytest.raises(ValueError) as engine:
            _run(build_experiment(_compose()), eps=-1.0)
        assert proc.stderr == f"error: ilc.eps: {str(engine.value).split(': ', 1)[1]}\n"
    assert "running" not in proc.stdout + proc.stderr and not (tmp_path / "run" / "summary.json").exists()


@pytest.mark.slow
def test_cli_main_job_from_another_directory(tmp_path):
    run_dir = tmp_path / "run"
    proc = _cli(COARSE + ["gain_sets=[set1]", "output.figures=false", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _check_run_dir(run_dir, 2)
    assert (run_dir / "jilc.log").is_file() and "rho = nan" in proc.stdout


@pytest.mark.slow
def test_a_sweep_preset_records_a_failed_job_aggregates_and_resumes(tmp_path):
    """robustness with disturbance.scale swept over 0 and -1: the second job is refused by the
    engine, recorded as failed.json; sweep_summary.csv has the preset's swept keys as columns."""
    sweep_dir = tmp_path / "multi"
    args = ["-m", "+sweeps=robustness", *COARSE, "ilc.max_iterations=2", "output.figures=false", "gain_sets=[set1]",
            "estimate.mass_scale=1.0", "disturbance.scale=0.0,-1.0", f"hydra.sweep.dir={sweep_dir}"]
    proc = _cli(args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (sweep_dir / "0" / "summary.json").is_file() and not (sweep_dir / "1" / "summary.json").exists()
    failed = json.loads((sweep_dir / "1" / "failed.json").read_text())
    assert failed["error"].startswith("disturbance.scale: must be finite and >= 0")
    with (sweep_dir / "sweep_summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["job"], r["status"], r["disturbance.scale"], r["estimate.mass_scale"]) for r in rows] == [
        ("0", "ok", "0.0", "1.0"), ("0", "ok", "0.0", "1.0"), ("1", "failed", "-1.0", "1.0")]
    assert list(rows[0])[:4] == ["job", "status", "estimate.mass_scale", "disturbance.scale"]
    assert [r["run"] for r in rows[:2]] == ["0", "1"] and rows[2]["error"] == failed["error"]
    before = (sweep_dir / "0" / "summary.json").stat().st_mtime_ns
    again = _cli([*args, "resume=true"], cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("complete, skipped") == 1
    assert (sweep_dir / "0" / "summary.json").stat().st_mtime_ns == before
    # the report rebuilds the table, the figures and the same sweep_summary.csv from disk
    from jilc.app.report import report

    first = (sweep_dir / "sweep_summary.csv").read_text()
    assert report(sweep_dir) == [sweep_dir / "0"]
    assert (sweep_dir / "sweep_summary.csv").read_text() == first
    assert (sweep_dir / "0" / "error_norm.png").read_bytes()[:8] == PNG


def test_report_on_a_missing_directory_is_a_clean_error(tmp_path, capsys):
    from jilc.app.report import main

    assert main([str(tmp_path)]) == 2 and "summary.json" in capsys.readouterr().err


# Runs the CLI with a checkpoint hook: after saving iteration STOP's checkpoint it prints a
# line and blocks, so the test's signal lands at a known point (no sleeping, no polling).
HOOKED_CLI = """
import sys
import jilc.app.checkpoint as c
save, stop = c.save, int(sys.argv[1])
def save_then_wait(path, state, fp):
    save(path, state, fp)
    if int(state["next_k"]) == stop:
        print("checkpoint", stop, flush=True)
        sys.stdin.readline()
c.save = save_then_wait
from jilc.app.cli import cli
cli(sys.argv[2:])
"""
STOP = 3


def _slow_job(run_dir):
    return ["sim.dt=0.02", "ilc.max_iterations=6", "ilc.mu=1e-6", "gain_sets=[set1,set2]", "output.figures=false",
            "output.rho=false", "output.progress=false", "output.checkpoint_interval=0", f"hydra.run.dir={run_dir}"]


def _interrupt(run_dir, sig):
    proc = subprocess.Popen([sys.executable, "-c", HOOKED_CLI, str(STOP), *_slow_job(run_dir)], cwd=run_dir.parent,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("checkpoint"):
            break
    assert proc.poll() is None, "the job ended before its checkpoint"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


@pytest.mark.slow
@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_leaves_complete_files_and_resume_equals_uninterrupted(tmp_path, sig, status):
    run_dir = tmp_path / "run"
    code, err = _interrupt(run_dir, sig)
    assert code == status, err[-2000:]
    assert "resume=true" in err and "Traceback" not in err
    assert not (run_dir / "summary.json").exists() and not list(run_dir.glob(".*.tmp"))
    with np.load(run_dir / "checkpoint.npz") as z:
        assert int(z["next_k"]) == STOP and z["u"].shape[1] == 4
    if sig == signal.SIGINT:
        return
    again = _cli([*_slow_job(run_dir), "resume=true"], cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"resuming {run_dir} at iteration {STOP}" in again.stdout + again.stderr
    ref_dir = tmp_path / "ref"
    run_job(_compose([a for a in _slow_job(ref_dir) if not a.startswith("hydra.")]), ref_dir)
    a, b = load(run_dir), load(ref_dir)
    assert a.runs == b.runs
    for key in ("u", "q", "max_abs_error", "stop_time", "traj"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert not (run_dir / "checkpoint.npz").exists()
