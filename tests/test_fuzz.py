"""Fuzzed configs: every input either runs cleanly (finite results) or ends with a
one-line ConfigError naming a key."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import jilc
from jilc.app import CONFIG_DIR, ConfigError, build_experiment

with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
    BASE = OmegaConf.to_container(compose("config"), resolve=True)

BAD_FLOATS = [0.0, -1.0, math.nan, math.inf, -math.inf]
OVERRIDES = {
    ("sim", "dt"): st.sampled_from([0.1, 0.2, 0.2, 1e9] + BAD_FLOATS),
    ("sim", "substeps"): st.sampled_from([1, 1, 2, 0, -1, 1.5]),
    ("ilc", "eps"): st.sampled_from([0.3, 0.05, 10.0] + BAD_FLOATS),
    ("ilc", "mu"): st.sampled_from([0.005, 1.0] + BAD_FLOATS),
    ("ilc", "max_iterations"): st.sampled_from([1, 2, 0, -3, 2.5]),
    ("ilc", "bounds"): st.sampled_from([
        None, {"q_min": [-5, -5, -5], "q_max": [5, 5, 5]}, {"q_min": [1, 1, 1], "q_max": [0, 0, 0]},
        {"q_min": [-5, 3, -5], "q_max": [5, 5, 5]}, {"q_min": [-5, -5], "q_max": [5, 5]}]),
    ("robot", "radius"): st.sampled_from([0.02, 0.02, 0.05] + BAD_FLOATS),
    ("robot", "masses"): st.sampled_from([[0.15, 0.5, 0.35], [0.15, 0.5], [0.15, -0.5, 0.35], "heavy"]),
    ("estimate", "mass_scale"): st.sampled_from([[1.9282] * 3, [1.0] * 3, [4.0] * 3, [0.0, 1.0, 1.0]]),
    ("disturbance", "scale"): st.sampled_from([1.0, 0.0, 2.0, -1.0, math.nan]),
    ("gains", "custom", "Kp"): st.sampled_from([None, [100, 120, 130], [-1, 1, 1], [1, 2],
                                                [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [math.inf, 1, 1]]),
    ("algorithms",): st.sampled_from([["bea"], ["co"], ["bea", "co"], ["ilc"], ["pid"], []]),
    ("gain_sets",): st.sampled_from([["set1"], ["set2", "set3"], ["set9"], []]),
}


def _apply(cfg, path, value):
    node = cfg
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


@st.composite
def configs(draw):
    cfg = OmegaConf.to_container(OmegaConf.create(BASE))  # a deep copy
    for path, strategy in OVERRIDES.items():
        if draw(st.booleans()):
            _apply(cfg, path, draw(strategy))
    cfg["sim"]["dt"] = cfg["sim"]["dt"] if cfg["sim"]["dt"] != 1e-3 else 0.2  # keep runs short
    return cfg


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs())
def test_every_config_runs_or_fails_cleanly(cfg):
    try:
        exp = build_experiment(cfg)
    except ConfigError as err:
        msg = str(err)
        assert "\n" not in msg and ": " in msg
        key = msg.split(":")[0]
        assert key.split(".")[0].split("[")[0] in cfg, msg
        return
    kwargs = dict(exp.kwargs, max_iterations=min(exp.kwargs["max_iterations"], 2))
    res = jilc.run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms), **kwargs)
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.q))
    for b in range(res.batch):
        k = res.iterations[b]
        measured = res.max_abs_error[b, : k + 1]
        assert np.all(np.isfinite(measured)) or res.diverged[b]
