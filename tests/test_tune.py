"""The gain tuner (jilc.tune): gradients, Adam, bad input, the tuned preset, the committed run."""

from __future__ import annotations

import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import jilc
from jilc.app import CONFIG_DIR, ROOT, build_experiment
from jilc.app.tuning.job import run_tuning
from jilc.tune.run import (CheckSettings, TuneSettings, _problem, mass_factors, perturbed_robot,
                           tune_gains, value_and_grad_fn)
from jilc.tune.objective import diag_gains, gains_of, theta_of
from jilc.tune.surrogate import SurrogateSettings

TUNING = json.loads((ROOT / "docs" / "tuning.json").read_text())

# A short horizon: T = 1 s at a 2e-2 step, K = 2 iterations, the nominal robot and one
# perturbed one, BEA and CO (the gradient test and the Adam test share one compile).
TINY = SurrogateSettings(dt=2e-2, iterations=2, sharpness=0.02)
TINY_SETTINGS = TuneSettings(steps=3, learning_rate=0.05, starts=1, robots=2, surrogate=TINY)
ENGINE = dict(T=1.0, dt=2e-2, max_iterations=3)


def _tiny():
    robot, estimate, kw = jilc.calibrated_model()
    return robot, estimate, {**kw, **ENGINE}


def _compose(overrides=()):
    from jilc.app.tuning import schema  # noqa: F401  (registers the structured config)

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("tune", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"])
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.slow
def test_objective_gradient_matches_central_differences():
    robot, estimate, kw = _tiny()
    s = TINY_SETTINGS
    factors = mass_factors(s.robots, s.mass_range, s.seed, robot.n)
    problem = _problem(robot, estimate, ["bea", "co"], factors, kw)
    start = diag_gains(jilc.paper_gains("set3"))
    fn = value_and_grad_fn(problem, s.surrogate, start, 1)
    theta = np.random.default_rng(3).normal(0.0, 0.3, (4, robot.n))
    value, grad, out = fn(jnp.asarray(theta[None]))
    assert np.isfinite(value[0]) and np.all(np.isfinite(grad))
    assert float(np.max(out.cut)) > 0.5  # the smooth stop is active: a trial of the batch is cut
    h = 1e-5
    fd = np.zeros_like(theta)
    for idx in np.ndindex(theta.shape):
        e = np.zeros_like(theta)
        e[idx] = h
        up, down = (float(fn(jnp.asarray((theta + sgn * e)[None]))[0][0]) for sgn in (1, -1))
        fd[idx] = (up - down) / (2 * h)
    np.testing.assert_allclose(np.asarray(grad[0]), fd, rtol=2e-4, atol=2e-6 * np.abs(fd).max())


def test_gains_are_positive_and_theta_inverts_them():
    start = diag_gains(jilc.paper_gains("set3"))
    g = gains_of(jnp.full((4, 3), -30.0), start)
    assert all(np.all(np.asarray(v) > 0) for v in g.values())
    g = {f: np.asarray(v) for f, v in gains_of(jnp.asarray(np.linspace(-2, 3, 12).reshape(4, 3)), start).items()}
    back = gains_of(jnp.asarray(theta_of(g, start)), start)
    for f in g:
        np.testing.assert_allclose(np.asarray(back[f]), g[f], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(gains_of(jnp.zeros((4, 3)), start)["Kp"]), start["Kp"])


@pytest.mark.slow
def test_adam_lowers_the_objective_from_a_fixed_start():
    robot, estimate, kw = _tiny()
    res = tune_gains(robot, estimate, jilc.paper_gains("set3"), ["bea", "co"], TINY_SETTINGS, **kw)
    obj = res.objective[:, 0]
    assert obj.shape == (TINY_SETTINGS.steps + 1,)
    assert obj[-1] < obj[0] - 1e-3, obj
    assert res.best_objective[0] == obj.min()
    assert res.engine_trials == int(np.sum(res.engine_iterations + 1)) > 0
    assert all(np.all(np.diag(m) > 0) for m in res.gains)


def test_perturbed_robots_scale_link_mass_and_inertia():
    robot = jilc.paper_robot(0.03)
    f = mass_factors(3, (0.8, 1.2), 0, 3)
    np.testing.assert_array_equal(f[0], 1.0)
    assert np.all((f >= 0.8) & (f <= 1.2))
    batch = perturbed_robot(robot, f)
    for b in range(3):
        other = jilc.paper_robot(0.03, masses=np.asarray(robot.masses) * f[b])
        np.testing.assert_allclose(batch.masses[b], other.masses, rtol=1e-15)
        np.testing.assert_allclose(batch.inertias[b], other.inertias, rtol=1e-12)


@pytest.mark.parametrize("override,key", [
    ("tune.learning_rate=0", "tune.learning_rate"),
    ("tune.learning_rate=-0.1", "tune.learning_rate"),
    ("tune.surrogate.iterations=0", "tune.surrogate.iterations"),
    ("tune.mass_range=[1.2,0.8]", "tune.mass_range"),
    ("tune.steps=0", "tune.steps"),
    ("tune.starts=0", "tune.starts"),
    ("tune.surrogate.dt=-1", "tune.surrogate.dt"),
    ("tune.start=nope", "tune.start"),
    ("disturbance.placement=output", "disturbance.placement"),
])
def test_bad_tuner_input_is_one_line_naming_the_key(override, key, tmp_path):
    with pytest.raises(ValueError) as err:
        run_tuning(_compose([override]), tmp_path)
    msg = str(err.value)
    assert msg.startswith(f"{key}: ") and "\n" not in msg, msg
    assert not any(tmp_path.iterdir())  # refused before any work


@pytest.mark.slow
def test_bad_tuner_input_on_the_command_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "jilc.tune", "tune.learning_rate=0", f"hydra.run.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == "error: tune.learning_rate: must be finite and > 0, got 0.0"


def test_the_tuner_config_composes_with_the_main_jobs_keys():
    cfg = _compose(["tune.steps=5", "sim.dt=2e-3", "grid=kp_lp"])
    assert cfg["tune"]["steps"] == 5 and cfg["sim"]["dt"] == 2e-3 and cfg["grid"]["enabled"]
    assert cfg["gain_sets"] == ["set3"] and cfg["tune"]["start"] == "set3"
    assert cfg["tune"]["surrogate"] == {k: getattr(SurrogateSettings(), k) for k in cfg["tune"]["surrogate"]}
    assert cfg["tune"]["check"] == {"robots": CheckSettings().robots, "seed": CheckSettings().seed}
    # the defaults docs/model.md#12-the-gain-tuner states
    d = SurrogateSettings()
    assert (d.dt, d.substeps, d.sharpness, d.softmax_power, d.iterations, d.cut_penalty) == (5e-3, 1, 5e-3, 10, 8, 0.5)
    assert TuneSettings().mass_range == (0.8, 1.2)


def _main_compose(overrides=()):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"])
    return OmegaConf.to_container(cfg, resolve=True)


def _committed_tuned() -> jilc.Gains:
    exp = build_experiment(_main_compose(["gains=tuned"]))
    b = exp.gain_sets.index("tuned")
    return jilc.Gains(*[np.asarray(m[b]) for m in exp.gains])


@pytest.mark.slow
def test_the_committed_preset_runs_as_it_is_and_is_the_tuned_set():
    exp = build_experiment(_main_compose(["gains=tuned"]))
    assert set(exp.gain_sets) == {"set3", "tuned"} and exp.algorithms == ("bea", "co") * 2
    g = _committed_tuned()
    for f in jilc.Gains._fields:
        np.testing.assert_array_equal(np.diag(getattr(g, f)), TUNING["tuned"][f], err_msg=f)
    # a short run of the preset through the main job's engine call
    res = jilc.run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms),
                       **{**exp.kwargs, "dt": 0.05, "max_iterations": 2})
    assert res.iterations.shape == (4,) and not res.diverged.any()


@pytest.mark.slow
def _tuned_model() -> list:
    """Overrides of the model docs/tuning.json was tuned and checked on (its config)."""
    c = TUNING["config"]
    lst = lambda v: "[" + ",".join(repr(float(x)) for x in v) + "]"  # noqa: E731
    return [f"robot.radius={c['robot']['radius']!r}", f"estimate.radius={c['estimate']['radius']!r}",
            f"estimate.mass_scale={lst(c['estimate']['mass_scale'])}",
            f"estimate.com_scale={lst(c['estimate']['com_scale'])}",
            f"estimate.inertia_scale={lst(c['estimate']['inertia_scale'])}",
            f"disturbance.scale={c['disturbance']['scale']!r}",
            f"disturbance.placement={c['disturbance']['placement']}", f"ilc.co_margin={c['ilc']['co_margin']!r}"]


def test_the_committed_tuned_gains_give_the_readme_counts_on_the_nominal_robot():
    """On the model of docs/tuning.json's config (the file records it; docs/tuning.md names it)."""
    exp = build_experiment(_main_compose(["gains=tuned", "gain_sets=[tuned]", *_tuned_model()]))
    assert TUNING["engine"]["dt"] == exp.kwargs["dt"]
    res = jilc.run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms), **exp.kwargs)
    verdict = {r["algorithm"]: r for r in TUNING["verdict"] if r["set"] == "tuned"}
    for b, a in enumerate(exp.algorithms):
        assert res.converged[b] and res.iterations[b] == verdict[a]["nominal"], a


def test_the_committed_tuning_meets_its_targets_and_is_consistent():
    """docs/tuning.json, which docs/tuning.md renders: the tuned set beats set 3 and the
    grid's best, and the file's counts and settings agree with each other and with what
    the page says of them."""
    t, cfg = TUNING, TUNING["config"]["tune"]
    verdict = {(r["algorithm"], r["set"]): r for r in t["verdict"]}
    for a in ("bea", "co"):  # the targets: tuned below set 3 and the grid's best, nominal and robots
        tuned, s3, g = verdict[(a, "tuned")], verdict[(a, "set3")], verdict[(a, f"grid_{a}")]
        assert tuned["nominal"] < min(s3["nominal"], g["nominal"]) and tuned["max"] < min(s3["max"], g["max"]), a
        assert tuned["converged_all"] and tuned["nominal_cuts"] == 0
    methods = t["methods"]
    assert methods["tuned"]["total_trials"] < methods["grid"]["search_trials"]
    for m in methods.values():
        assert m["total_trials"] == m["search_trials"] + m["check_trials"]
    S, B = cfg["starts"], 2 * cfg["robots"]  # the surrogate's runs: starts x (BEA, CO) x robots
    assert (cfg["steps"] + 1) * cfg["surrogate"]["iterations"] * S * B == methods["tuned"]["surrogate_trials"]
    assert len(t["objective"]) == cfg["steps"] + 1 and len(t["check_robots"]) == cfg["check"]["robots"]
    assert cfg["mass_range"] == [0.8, 1.2] and cfg["clip"] == 1.0  # the page's "±20 %", "norm 1"
    assert cfg["surrogate"]["substeps"] == 1 and t["engine"]["dt"] == 1e-3 and t["engine"]["eps"] == 0.3
    best, grid = t["grid"]["best"], TUNING["config"]["grid"]  # 32 x 32 Kp x Lp, both algorithms
    assert grid["x"]["num"] * grid["y"]["num"] * 2 == t["grid"]["runs"] and grid["x"]["num"] == 32
    # the grid's best points lie at its edge, with one Kp, Kv and Lv (the page names them once)
    assert grid["x"]["name"] == "Kp" and best["bea"]["gains"]["Kp"][0] == grid["x"]["stop"]
    assert best["bea"]["gains"]["Kp"] == best["co"]["gains"]["Kp"]
    assert best["bea"]["gains"]["Kv"] == best["co"]["gains"]["Kv"] and best["bea"]["gains"]["Lv"] == best["co"]["gains"]["Lv"]
    # larger gains than set 3's for every joint, Kp and Lp most of all for joint 3; the
    # objective still fell at the last step
    set3 = diag_gains(jilc.paper_gains("set3"))
    for f in jilc.Gains._fields:
        ratio = np.asarray(t["tuned"][f]) / set3[f]
        assert ratio.min() > 1 and (f in ("Kv", "Lv") or ratio.argmax() == 2), f
    obj = [row[0] for row in t["objective"]]  # start 0: set 3 itself
    assert obj[-1] == min(obj) and t["chosen_start"] == 0


def test_the_tune_sweep_preset_sweeps_seeds():
    from jilc.app.tuning import schema  # noqa: F401

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("tune", overrides=["+sweeps=tune/seeds", f"hydra.searchpath=[file://{ROOT}]"],
                      return_hydra_config=True)
    assert dict(cfg.hydra.sweeper.params) == {"tune.seed": "0,1,2"}


@pytest.mark.slow
def test_the_surrogate_is_the_engines_trial_where_nothing_is_cut():
    """Unconstrained (ilc) runs have no stop: the surrogate's trials are then the engine's
    (same RK4, zero-order hold, feedback and learning update), for the nominal robot and
    for a robot with other link masses (the surrogate's sum of one-link parts)."""
    import jax

    from jilc.tune.surrogate import run_iterations

    robot, estimate, kw = _tiny()
    factors = np.array([[1.0, 1.0, 1.0], [0.85, 1.1, 1.2]])
    problem = _problem(robot, estimate, ["ilc"], factors, kw)
    gains = diag_gains(jilc.paper_gains("set3"))
    out = jax.jit(lambda: run_iterations(problem, SurrogateSettings(dt=kw["dt"], iterations=2), gains))()
    res = jilc.run_ilc(perturbed_robot(robot, factors), estimate, jilc.paper_gains("set3"), "ilc",
                       **{**kw, "max_iterations": 2})
    assert not res.converged.any() and res.iterations.tolist() == [1, 1]
    np.testing.assert_allclose(np.asarray(out.max_abs_error).T, res.max_abs_error.max(axis=-1), rtol=1e-9)
    np.testing.assert_array_equal(np.asarray(out.cut), 0.0)
