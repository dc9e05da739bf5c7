"""MuJoCo as an external plant (jilc/stepwise/mujoco.py), against jilc's own dynamics.

MuJoCo compiles the URDFs itself (the project's paper arm, example-robot-data's UR5):
its mass matrix (mj_fullM) and bias forces (qfrc_bias) equal jilc's; with the
feedback off its RK4 trial equals jilc's RK4 trial; with the (digital) feedback on
the trials agree to first order in MuJoCo's step; and the preset
+experiment=mujoco_ur5 learns BEA and CO to the goal.
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import jilc  # noqa: E402
from jilc import stepwise as sw  # noqa: E402
from jilc.engine.components.feedback import ComputedTorque, FeedbackParams  # noqa: E402
from jilc.model.urdf import PAPER_ARM_URDF, example_robot_urdf  # noqa: E402
from jilc.stepwise import mujoco as jm  # noqa: E402
from jilc.stepwise.simulator import SimulatedArm  # noqa: E402

from .test_app import ROOT, _compose  # noqa: E402

DT = 1e-2


def _still(t):
    """A reference at rest (q''_d = q'_d = 0): with Kp = Kv = 0 the feedback (3.1) is zero."""
    z = jnp.zeros(jnp.shape(t) + (3,))
    return z + jnp.array([0.3, -0.5, 0.8]), z, z


@pytest.mark.parametrize("name,tip", [("paper", None), ("ur5", "wrist_3_link")])
def test_mass_matrix_and_bias_forces_equal_jilcs(name, tip):
    path = PAPER_ARM_URDF if name == "paper" else example_robot_urdf(name)
    model = jm.load_model(path)
    robot = jilc.robot_from_urdf(path, tip=tip)
    assert model.nv == robot.n
    again = mujoco.MjModel.from_xml_string(jm.mjcf(model))  # the MJCF it writes (9 digits) compiles back
    rng = np.random.default_rng(0)
    for _ in range(2):  # jilc's dynamics once per state, against both MuJoCo models
        q, qd = rng.uniform(-1.5, 1.5, robot.n), rng.uniform(-2, 2, robot.n)
        A = np.asarray(jilc.mass_matrix(robot, q))
        b = np.asarray(jilc.bias_forces(robot, q, qd))
        for m, tol in ((model, 1e-12), (again, 1e-6)):
            d = mujoco.MjData(m)
            d.qpos[:], d.qvel[:] = q, qd
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            assert np.max(np.abs(M - A)) <= tol * max(1.0, np.max(np.abs(A)))
            assert np.max(np.abs(d.qfrc_bias - b)) <= tol * max(1.0, np.max(np.abs(b)))


@pytest.fixture(scope="module")
def paper():
    robot, estimate, _ = jilc.calibrated_model()
    return robot, estimate, jilc.paper_gains("set1")


def test_trials_equal_jilcs_rk4_open_loop_and_agree_to_first_order_closed_loop(paper):
    """With Kp = Kv = 0 and the reference at rest the feedback is zero: MuJoCo's RK4 trial is
    jilc's. With the feedback on it is held over each MuJoCo step h (jilc's acts at every
    RK4 stage): the difference halves with h."""
    robot, estimate, g = paper
    off = jilc.Gains(Kp=np.zeros((3, 3)), Kv=np.zeros((3, 3)), Lp=g.Lp, Lv=g.Lv)
    opts = dict(dt=DT, T=1.0, reference=_still)
    L = sw.init(estimate, g, "ilc", **opts)
    u = 0.5 * np.sin(L.t[:, None] * np.array([1.0, 2.0, 3.0]))
    model = jm.model_of_robot(robot)
    tj = SimulatedArm(robot, estimate, off, disturbance_scale=0.0, **opts).run(u, sw.monitor_function(L))
    tm = jm.MujocoArm(model, estimate, off, **opts).run(u, L)  # one RK4 step of dt per sample, as jilc's
    assert np.max(np.abs(tj.q - tj.q[0])) > 10.0  # the arm swings far under gravity and u
    assert np.max(np.abs(tm.q - tj.q)) < 1e-11
    assert np.max(np.abs(tm.qd - tj.qd)) < 1e-10
    assert np.max(np.abs(tm.qdd - tj.qdd)) < 1e-8
    # closed loop: the arm holds the rest position against u
    tj = SimulatedArm(robot, estimate, g, disturbance_scale=0.0, **opts).run(u, sw.monitor_function(L))
    diff = []
    for S in (2, 4):
        arm = jm.MujocoArm(model, estimate, g, substeps=S, **opts)
        diff.append(np.max(np.abs(arm.run(u, L).q - tj.q)))
    assert 1.6 < diff[0] / diff[1] < 2.4 and diff[1] < 1e-2, diff  # the hold of the digital feedback: O(h)
    # the adapter's u_fb is the feedback component's (3.1)
    y, yd = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.1, -0.4])
    nest = lambda a: tuple(tuple(float(x) for x in row) for row in np.asarray(a))  # noqa: E731
    q_d, qd_d, qdd_d = (r[7] for r in arm.ref)
    ref = ComputedTorque().torque(FeedbackParams(nest(g.Kp), nest(g.Kv)), nest(arm.Ahat(y)),
                                  list(q_d - y), list(qd_d - yd), list(qdd_d))
    np.testing.assert_allclose(arm.u_fb(7, y, yd), np.array(ref, dtype=np.float64), rtol=1e-13, atol=1e-12)


def test_the_mujoco_ur5_preset_learns_bea_and_co_to_the_goal(tmp_path):
    from jilc.app.mujoco import run_mujoco

    report = run_mujoco(_compose(["+experiment=mujoco_ur5"]), tmp_path)
    assert [r["algorithm"] for r in report["runs"]] == ["bea", "co"] and report["n"] == 6
    assert all(r["converged"] for r in report["runs"])
    assert json.loads((tmp_path / "mujoco.json").read_text()) == report
    committed = json.loads((ROOT / "docs" / "results" / "mujoco_ur5.json").read_text())  # the page's numbers
    for key in ("robot", "n", "dt", "substeps", "integrator", "mu"):
        assert committed[key] == report[key], key
    for ours, theirs in zip(report["runs"], committed["runs"]):
        for key in ("algorithm", "gain_set", "iterations", "cut_trials", "converged"):
            assert ours[key] == theirs[key], key


def test_a_chain_shorter_than_the_mujoco_model_names_robot_tip(tmp_path):
    from jilc.app.errors import ConfigError
    from jilc.app.mujoco import run_mujoco

    with pytest.raises(ConfigError, match=r"^robot\.tip: the MuJoCo model of the URDF has 6 joints, the chain 3"):
        run_mujoco(_compose(["robot=urdf"]), tmp_path)
    assert not list(tmp_path.iterdir())  # nothing written
