"""The MJX plant (jilc/engine/components/mjx_plant.py) inside run_ilc, against the closed form.

MuJoCo compiles the calibrated paper arm from jilc's URDF writer (no contacts, no
joint limits); run_ilc with ``plant=MjxPlant.of(model)`` computes q'' by MJX's
forward dynamics at every RK4 stage. Two trials (trial 0, the update (3.2), trial 1)
on a short horizon: positions, error maxima and u equal the closed-form plant's to
1e-12; a batch of two runs equals each run alone. One MJX program per batch width
(its compilation is most of this file's time).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("mujoco.mjx")

import jilc  # noqa: E402
from jilc.bench.mjx_plant import ROWS  # noqa: E402
from jilc.engine.components.mjx_plant import MjxPlant  # noqa: E402
from jilc.engine.components.plant import PLANTS  # noqa: E402
from jilc.model.urdf import example_robot_urdf  # noqa: E402
from jilc.stepwise.mujoco import load_model, model_of_robot  # noqa: E402

SETS = ("set1", "set2")
TOL = 1e-12  # [rad], [N m]: MJX's forward dynamics and the scanned RK4 against the closed form's


def _opts(kw):
    return dict(dt=1e-2, T=0.2, max_iterations=2, mu=1e-9, **kw)


@pytest.fixture(scope="module")
def arm():
    robot, estimate, kw = jilc.calibrated_model()
    return robot, estimate, kw, MjxPlant.of(model_of_robot(robot))


@pytest.fixture(scope="module")
def singles(arm):
    """Each gain set alone, on MJX and on the closed form."""
    robot, estimate, kw, plant = arm
    out = []
    for s in SETS:
        g = jilc.paper_gains(s)
        out.append((jilc.run_ilc(robot, estimate, g, "bea", plant=plant, **_opts(kw)),
                    jilc.run_ilc(robot, estimate, g, "bea", **_opts(kw))))
    return out


def test_the_mjx_plants_trials_equal_the_closed_forms(singles):
    for mjx, ref in singles:
        assert mjx.trials[0] == ref.trials[0] == 2  # trial 0, u_1 by (3.2), trial 1
        assert np.max(np.abs(ref.u)) > 0.1  # learning happened
        for field in ("q", "u", "max_abs_error"):
            assert np.max(np.abs(getattr(mjx, field) - getattr(ref, field))) <= TOL, field
        np.testing.assert_array_equal(mjx.cut, ref.cut)


def test_a_batch_of_two_on_mjx_equals_each_run_alone(arm, singles):
    robot, estimate, kw, plant = arm
    res = jilc.run_ilc(robot, estimate, jilc.stack_gains([jilc.paper_gains(s) for s in SETS]), "bea", plant=plant,
                       **_opts(kw))
    for b, (single, _) in enumerate(singles):
        assert res.trials[b] == single.trials[0]
        for field in ("q", "u", "max_abs_error"):
            assert np.max(np.abs(getattr(res, field)[b] - getattr(single, field)[0])) <= TOL, field


def test_the_plant_option_is_checked_before_any_run(arm):
    robot, estimate, kw, plant = arm
    with pytest.raises(ValueError, match=r"^plant: unknown name 'nope'"):
        jilc.run_ilc(robot, estimate, jilc.paper_gains("set1"), "bea", plant="nope", **_opts(kw))
    wrong = MjxPlant.of(load_model(example_robot_urdf("ur5")))
    with pytest.raises(ValueError, match=r"^plant: the MJX model has nq=6, nv=6; the robot has n=3"):
        jilc.run_ilc(robot, estimate, jilc.paper_gains("set1"), "bea", plant=wrong, **_opts(kw))
    with pytest.raises(ValueError, match=r"^plant: MjxPlant.of expects a mujoco.MjModel"):
        MjxPlant.of(robot)
    PLANTS.register(dataclasses.replace(plant, name="mjx_test_arm"), replace=True)  # a name for run_ilc(plant=)
    assert PLANTS.resolve("mjx_test_arm").model is plant.model


def test_the_committed_bench_rows_are_the_three_plants_of_one_batch():
    out = json.loads((Path(__file__).resolve().parents[1] / "docs" / "results" / "bench_mjx.json").read_text())
    assert out["command"].startswith("python -m jilc.bench --mjx") and "--json" in out["command"].split()
    rows = out["rows"]
    assert [r["plant"] for r in rows] == list(ROWS)
    assert len({(r["batch"], r["dt"], r["samples"], r["n"]) for r in rows}) == 1  # the same batch on each plant
    for r in rows:
        assert r["trial_steps_per_s"] == pytest.approx(r["batch"] * r["samples"] / r["s_per_trial"])


def test_a_rate_limited_actuator_acts_on_the_mjx_plant_as_on_the_closed_form(arm):
    """The actuator's rate band (arm.torque_rate_limit) reaches the MJX plant's stages too."""
    robot, estimate, kw, plant = arm
    g, opts = jilc.paper_gains("set1"), _opts(dict(kw, torque_rate_limit=20.0))
    mjx = jilc.run_ilc(robot, estimate, g, "bea", plant=plant, **opts)
    ref = jilc.run_ilc(robot, estimate, g, "bea", **opts)
    assert np.max(ref.saturated_time) > 0  # the band binds
    np.testing.assert_allclose(mjx.saturated_time, ref.saturated_time, atol=1e-12)
    for field in ("q", "u", "max_abs_error"):
        np.testing.assert_allclose(getattr(mjx, field), getattr(ref, field), rtol=0, atol=TOL, err_msg=field)
