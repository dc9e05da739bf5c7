"""Fuzzed configs: an oracle written here says, per drawn config, which keys are bad; the
app must raise a one-line ConfigError naming one of them, or, when none is bad, run
with finite results (diverged runs included).

Hypothesis is derandomised (the same examples on every run, in CI too) unless
JILC_FUZZ_EXPLORE=1 asks for new ones.
"""

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import jilc
from jilc.app import ConfigError, build_experiment
from jilc.results import run_records

pytestmark = pytest.mark.slow  # hypothesis: many configs, each built and run

EXPLORE = os.environ.get("JILC_FUZZ_EXPLORE") == "1"
BAD_FLOATS = [0.0, -1.0, math.nan, math.inf, -math.inf]
INSIDE, OUTSIDE = [-5, -5, -5], [-5, 3, -5]  # q_min with q_d(0) = (0, 2, 0.8) inside / outside the box


def _bad(key, values):
    return [(v, key) for v in values]


# key -> [(value, the key an error must name, or None when the value is valid)]
OPTIONS = {
    "sim.dt": [(0.1, None), (0.2, None)] + _bad("sim.dt", [1e9] + BAD_FLOATS),
    "sim.substeps": [(1, None), (2, None)] + _bad("sim.substeps", [0, -1, 1.5]),
    "ilc.eps": [(0.3, None), (0.05, None), (10.0, None)] + _bad("ilc.eps", BAD_FLOATS),
    "ilc.mu": [(0.005, None), (1.0, None)] + _bad("ilc.mu", BAD_FLOATS),
    "ilc.max_iterations": [(1, None), (2, None)] + _bad("ilc.max_iterations", [0, -3, 2.5]),
    "ilc.bounds": [(None, None), ({"q_min": INSIDE, "q_max": [5, 5, 5]}, None),
                   ({"q_min": OUTSIDE, "q_max": [5, 5, 5]}, "co-only"),
                   ({"q_min": [1, 1, 1], "q_max": [0, 0, 0]}, "ilc.bounds"),
                   ({"q_min": [-5, -5], "q_max": [5, 5]}, "ilc.bounds")],
    "robot.radius": [(0.02, None), (0.05, None)] + _bad("robot.radius", BAD_FLOATS),
    "robot.masses": [([0.15, 0.5, 0.35], None), ([0.3, 0.4, 0.2], None)]
    + _bad("robot.masses", [[0.15, 0.5], [0.15, -0.5, 0.35], "heavy"]),
    "estimate.mass_scale": [([1.9282] * 3, None), (1.0, None), (4.0, None)]
    + _bad("estimate.mass_scale", [[0.0, 1.0, 1.0], -1.0]),
    "disturbance.scale": [(1.0, None), (0.0, None), (2.0, None)] + _bad("disturbance.scale", [-1.0, math.nan]),
    "gains.learning_scale": [(1.0, None), (30.0, None)] + _bad("gains.learning_scale", [-1.0, math.nan]),
    "gains.custom.Kp": [(None, None), ([100, 120, 130], None), ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], None)]
    + _bad("gains.custom.Kp", [[-1, 1, 1], [1, 2], [math.inf, 1, 1]]),
    "algorithms": [(["bea"], None), (["co"], None), (["bea", "co"], None), (["ilc"], None)]
    + _bad("algorithms", [["pid"], []]),
    "gain_sets": [(["set1"], None), (["set2", "set3"], None), (["set9"], "gain_sets"), ([], "empty")],
}


def _set(cfg, key, value):
    *path, last = key.split(".")
    for part in path:
        cfg = cfg.setdefault(part, {})
    cfg[last] = value


@st.composite
def configs(draw, with_bad_values: bool):
    """A config (overrides of the schema's defaults) and the keys an error may name.

    Every drawn key gets a valid value; ``with_bad_values`` adds one or two bad ones.
    Whether the config is valid is then the oracle's call (below), not the drawer's.
    """
    cfg = {"sim": {"dt": 0.2}, "ilc": {"max_iterations": 2}}  # short runs unless drawn
    drawn, blames = {}, {}
    for key, options in OPTIONS.items():
        if draw(st.booleans()):
            drawn[key], blames[key] = draw(st.sampled_from([o for o in options if o[1] is None]))
    if with_bad_values:
        keys = [k for k, options in OPTIONS.items() if any(b for _, b in options)]
        for key in draw(st.lists(st.sampled_from(keys), min_size=1, max_size=2, unique=True)):
            drawn[key], blames[key] = draw(st.sampled_from([o for o in OPTIONS[key] if o[1] is not None]))
    for key, value in drawn.items():
        _set(cfg, key, value)
    bad = {b for b in blames.values() if b not in (None, "co-only", "empty")}
    if blames.get("ilc.bounds") == "co-only" and "co" in drawn.get("algorithms", ["bea", "co"]):
        bad.add("ilc.bounds")  # q_d(0) outside the box matters to CO runs only
    if blames.get("gain_sets") == "empty" and drawn.get("gains.custom.Kp") is None:
        bad.add("gain_sets")  # no gain set at all (a custom Kp adds the set `custom`)
    return cfg, bad


def _names_a_bad_key(message, bad):
    key = message.split(": ", 1)[0]
    return any(key == b or key.startswith((b + ".", b + "[")) for b in bad)


SETTINGS = dict(deadline=None, derandomize=not EXPLORE, database=None, suppress_health_check=[HealthCheck.too_slow])


def _check(cfg, bad):
    """The oracle's verdict: a ConfigError naming a bad key, or finite results."""
    try:
        exp = build_experiment(cfg)
    except ConfigError as err:
        msg = str(err)
        assert bad, f"a valid config was refused: {msg}"
        assert "\n" not in msg and _names_a_bad_key(msg, bad), (msg, bad)
        return
    assert not bad, f"no error for the bad keys {bad}"
    res = jilc.run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms), **exp.kwargs)
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.q))
    for b in range(res.batch):  # diverged runs too: their statistics stop before the divergence
        measured = slice(0, res.iterations[b] + 1)
        assert np.all(np.isfinite(res.max_abs_error[b, measured])), b
        assert np.all(np.isfinite(res.error_norm_max[b, measured])) and np.all(np.isfinite(res.stop_time[b, measured]))
    for r in run_records(res, exp.gain_sets):
        assert None not in r["final_max_abs_error"] + r["max_error_norm"] + r["stop_times"], r


@settings(max_examples=60, **SETTINGS)
@given(configs(with_bad_values=True))
def test_a_config_with_bad_values_fails_naming_one_of_them(drawn):
    _check(*drawn)


@settings(max_examples=4, **SETTINGS)  # each example compiles and runs the engine (~2 s)
@given(configs(with_bad_values=False))
@example(({"sim": {"dt": 0.1}, "ilc": {"max_iterations": 3}, "algorithms": ["ilc", "bea"], "gain_sets": ["set1"],
           "gains": {"learning_scale": 30.0}}, set()))  # the ilc run diverges in trial 0
def test_a_config_of_valid_values_runs_with_finite_results(drawn):
    _check(*drawn)
