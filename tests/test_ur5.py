"""robot=urdf and the +experiment=ur5_sines preset (README "Your own robot"): the chain and
its limits against the URDF's XML, the estimate against the paper's own construction, the
joint limits as the CO box, and the preset run end to end: six runs, all converge."""

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import jilc
from jilc.app import ConfigError, build_experiment, run_job
from jilc.engine.gains import PAPER_GAINS
from jilc.model.calibrated import CALIBRATED
from jilc.model.references import Sines
from jilc.model.urdf import PAPER_ARM_URDF, example_robot_urdf

from .test_app import PNG, _compose

UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
              "wrist_3_joint")
PRESET = ["+experiment=ur5_sines"]


def _xml_limits(path, joints):
    """(lower, upper) of ``joints`` read from the URDF's XML."""
    limit = {j.get("name"): j.find("limit") for j in ET.parse(path).getroot().findall("joint")}
    return tuple(np.array([float(limit[j].get(k)) for j in joints]) for k in ("lower", "upper"))


def test_preset_is_the_ur5_arm_on_sines_inside_its_limits_with_the_urdf_box():
    cfg = _compose(PRESET)
    exp = build_experiment(cfg)
    assert exp.robot.n == 6 and exp.algorithms == ("bea", "co", "ilc") * 2
    assert exp.gain_sets == ("ur5_set1",) * 3 + ("ur5_set2",) * 3
    for b, name in ((0, "set1"), (3, "set2")):  # the paper's sets 1 and 2 on every joint
        for f in ("Kp", "Kv", "Lp", "Lv"):
            np.testing.assert_array_equal(np.asarray(exp.gains)[("Kp", "Kv", "Lp", "Lv").index(f)][b],
                                          PAPER_GAINS[name][f][0] * np.eye(6))
    chain = jilc.load_chain(example_robot_urdf("ur5"))
    assert chain.joints == UR5_JOINTS
    lower, upper = _xml_limits(example_robot_urdf("ur5"), UR5_JOINTS)
    np.testing.assert_array_equal(exp.kwargs["bounds"][0], lower)  # the URDF's limits are the CO box
    np.testing.assert_array_equal(exp.kwargs["bounds"][1], upper)
    assert exp.kwargs["co_margin"] is None and exp.kwargs["disturbance_placement"] == "acceleration"
    assert cfg["ilc"]["co_margin"] is None and (exp.kwargs["eps"], exp.kwargs["mu"]) == (0.3, 0.005)
    assert math.isclose(exp.robot.masses.max(), 8.393)  # the upper arm (README)
    ref = exp.kwargs["reference"]
    assert isinstance(ref, Sines) and ref.n == 6
    # |q_d,i| <= |offset_i| + sum_m |a_im|: inside the limits with room to spare
    reach = np.abs(ref.offsets) + np.abs(np.asarray(ref.amplitudes)).sum(axis=1)
    assert np.all(reach < np.minimum(-lower, upper) - 0.5)
    # the estimate: the same chain, link i's mass and inertia x mass_scale[i], COM x com_scale[i]
    e = cfg["estimate"]
    np.testing.assert_allclose(exp.estimate.masses, chain.robot.masses * e["mass_scale"], rtol=1e-15)
    np.testing.assert_allclose(exp.estimate.inertias, chain.robot.inertias * np.asarray(e["mass_scale"])[:, None, None],
                               rtol=1e-15)
    np.testing.assert_allclose(exp.estimate.coms, chain.robot.coms * np.asarray(e["com_scale"])[:, None], rtol=1e-15)


def test_urdf_of_the_paper_arm_gives_the_paper_robot_and_estimate():
    """robot.path = the paper's arm written as a URDF: the robot of jilc.paper_robot() and the
    estimate of jilc.paper_estimate() with the calibrated factors; no limits, so the default box."""
    exp = build_experiment(_compose(["robot=urdf", f"robot.path={PAPER_ARM_URDF}", "robot.tip=null"]))
    robot = jilc.paper_robot()
    estimate = jilc.paper_estimate(mass_scale=CALIBRATED["mass_scale"], com_scale=CALIBRATED["com_scale"],
                                   inertia_scale=CALIBRATED["inertia_scale"])
    for f in jilc.Robot._fields:
        np.testing.assert_allclose(getattr(exp.robot, f), getattr(robot, f), rtol=1e-12, atol=1e-15, err_msg=f)
        np.testing.assert_allclose(getattr(exp.estimate, f), getattr(estimate, f), rtol=1e-12, atol=1e-15,
                                   err_msg=f)
    assert exp.kwargs["bounds"] is None and exp.kwargs["co_margin"] == CALIBRATED["co_margin"]


def test_robot_urdf_alone_is_the_ur5_to_its_forearm_and_co_box_reference_drops_the_limits():
    exp = build_experiment(_compose(["robot=urdf"]))
    assert exp.robot.n == 3
    lower, upper = _xml_limits(example_robot_urdf("ur5"), UR5_JOINTS[:3])
    np.testing.assert_array_equal(exp.kwargs["bounds"][1], upper)
    exp = build_experiment(_compose(["robot=urdf", "ilc.co_box=reference"]))
    assert exp.kwargs["bounds"] is None and exp.kwargs["co_margin"] == CALIBRATED["co_margin"]


@pytest.mark.parametrize("overrides,message", [
    (["robot=urdf", "reference=sines", "reference.offsets=[0,0,3]"],
     r"reference: q_d of joint 3 reaches 3.8 at t = 0, outside its URDF limits \[-3.14159, 3.14159\]"),
    (["robot=urdf", "robot.path=no/such.urdf"], "robot.path: no such file 'no/such.urdf'"),
    (["robot=urdf", "robot.tip=gripper"], "robot.tip: ur5_robot.urdf: tip link 'gripper' is not in the URDF"),
    (["robot=urdf", "robot.name=ur7"], "robot.name: example robot 'ur7': unknown"),
    (["robot=urdf", "robot.tip=null"], r"estimate.mass_scale: expected a number or a list of 6"),
    (PRESET + ["reference=paper"], r"reference.kind: the paper's q_d \(3.3\) has 3 joints, the robot 6"),
    (PRESET + ["disturbance=paper"], r"disturbance.kind: the paper's eta \(3.7\) has 3 joints, the robot 6"),
    (["robot=urdf", "robot.tip=null", "estimate.mass_scale=1.2", "estimate.com_scale=1.0", "estimate.inertia_scale=null",
      "estimate.target_rho=0.5"], r"estimate.target_rho: a search over 12\^6 angles"),
])
def test_bad_urdf_values_are_one_line_errors_naming_the_key(overrides, message):
    with pytest.raises(ConfigError, match="^" + message):
        build_experiment(_compose(overrides))


def test_no_disturbance_on_six_joints_is_the_papers_kind_at_scale_zero():
    eta = build_experiment(_compose(PRESET + ["disturbance=paper", "disturbance.scale=0"])).kwargs["disturbance"]
    assert eta(np.linspace(0.0, 7.0, 11)).shape == (11, 6) and not np.any(eta(np.linspace(0.0, 7.0, 11)))


@pytest.mark.slow
def test_preset_runs_end_to_end_and_every_run_converges(tmp_path):
    """python -m jilc +experiment=ur5_sines (rho not computed: a 6-D search of its own)."""
    cfg = _compose(PRESET + ["output.progress=false", "output.rho=false"])
    summary = run_job(cfg, tmp_path)
    runs = summary["runs"]
    assert [(r["algorithm"], r["gain_set"]) for r in runs] == [(a, s) for s in ("ur5_set1", "ur5_set2")
                                                              for a in ("bea", "co", "ilc")]
    assert all(r["converged"] and not r["diverged"] for r in runs)
    assert all(max(r["final_max_abs_error"]) < cfg["ilc"]["mu"] and len(r["final_max_abs_error"]) == 6 for r in runs)
    # the README's table
    assert [(r["iterations"], r["cut_trials"]) for r in runs] == [(k, c) for k, c in UR5_TABLE]
    np.testing.assert_allclose([r["final_max_abs_error"] for r in runs], UR5_FINAL_ERRORS, rtol=5e-3)
    assert runs[0]["stop_times"][0] < cfg["sim"]["T"] - 0.1  # BEA's eps cuts set 1's first trial
    for co, ilc in ((runs[1], runs[2]), (runs[4], runs[5])):  # CO never cuts: it runs as ILC does
        assert co["final_max_abs_error"] == ilc["final_max_abs_error"] and co["iterations"] == ilc["iterations"]
    assert json.loads((tmp_path / "summary.json").read_text())["runs"] == runs
    for name in ("final_tracking.png", "error_norm.png", "iteration_duration.png", "stop_joints.png",
                 "excursions.png", "trajectories_0.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG, name
    assert math.isnan(summary["rho"])


# (iterations, cut trials) and final max |e_i| of BEA, CO, ILC x (ur5_set1, ur5_set2) at dt = 1e-3 (README)
UR5_TABLE = [(7, 1), (5, 0), (5, 0), (8, 0), (8, 0), (8, 0)]
UR5_FINAL_ERRORS = [
    (2.62e-04, 2.25e-03, 3.24e-03, 2.11e-03, 2.58e-04, 2.26e-04),
    (3.33e-04, 2.37e-03, 4.82e-03, 3.44e-03, 3.90e-04, 3.55e-04),
    (3.33e-04, 2.37e-03, 4.82e-03, 3.44e-03, 3.90e-04, 3.55e-04),
    (4.86e-04, 4.39e-03, 4.24e-03, 4.94e-03, 5.50e-04, 6.71e-04),
    (4.86e-04, 4.39e-03, 4.24e-03, 4.94e-03, 5.50e-04, 6.71e-04),
    (4.86e-04, 4.39e-03, 4.24e-03, 4.94e-03, 5.50e-04, 6.71e-04),
]
