"""MuJoCo as an external plant: a trial of u_k + u_fb through MuJoCo's own integrator.

:func:`load_model` reads a URDF (the project's paper arm, ``jilc/model/robots/``, or
a UR5 / Panda of example-robot-data) with MuJoCo's own URDF compiler, without its
meshes (the dynamics need the inertial data only), and :func:`mjcf` writes the
compiled model as MJCF. :class:`MujocoArm` runs a trial on such a model: at every
MuJoCo step (h = dt / substeps) the controller reads the joint positions and
velocities and applies u_k(t_j) + u_fb as joint torques, u_fb the feedback (3.1) of
``components/feedback.py`` with Ahat from a MuJoCo model of the controller's estimate
(``mj_fullM``); MuJoCo integrates (RK4 by default) with the torque held over the step.
At each sample t_j it records y_j, y'_j and y''_j (an exact sensor: MuJoCo's
acceleration under the command held from t_j), and calls the learner's monitor
(:func:`jilc.stepwise.monitor`), stopping the trial at the first flagged sample.

The feedback is digital (held over each MuJoCo step), jilc's is continuous (every
RK4 stage): a trial agrees with jilc's to O(h) (tests/test_mujoco.py measures it).
Needs the optional extra ``pip install -e '.[mujoco]'``.
"""

from __future__ import annotations

import functools
import pathlib
import re
import tempfile

import jax
import numpy as np

from ..engine.batch import prepare
from ..model.urdf import write_urdf
from .learner import Learner, monitor
from .trials import Trial

__all__ = ["load_model", "mjcf", "model_of_robot", "MujocoArm", "learn"]


def _mujoco():
    try:
        import mujoco
    except ImportError:  # pragma: no cover - the optional extra
        raise ImportError("mujoco: not installed (pip install -e '.[mujoco]')") from None
    return mujoco


def load_model(urdf, gravity=(0.0, 0.0, -9.81), integrator: str = "RK4"):
    """The ``mujoco.MjModel`` of a URDF file, its visual and collision meshes removed
    (MuJoCo's URDF compiler; its joints' limits and damping as the URDF gives them)."""
    mujoco = _mujoco()
    text = pathlib.Path(urdf).read_text()
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    text = re.sub(r"(<robot\b[^>]*>)", r'\1<mujoco><compiler discardvisual="true" fusestatic="false" '
                  r'balanceinertia="false"/></mujoco>', text, count=1)
    model = mujoco.MjModel.from_xml_string(text)
    model.opt.gravity[:] = gravity
    model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator}")
    return model


def model_of_robot(robot, **kwargs):
    """The MuJoCo model of a jilc :class:`~jilc.Robot` (through :func:`jilc.model.urdf.write_urdf`)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = write_urdf(robot, pathlib.Path(tmp) / "robot.urdf")
        return load_model(path, gravity=np.asarray(robot.gravity, dtype=np.float64), **kwargs)


def mjcf(model) -> str:
    """The MJCF text of a compiled model (``mujoco.mj_saveLastXML`` of a fresh compile)."""
    mujoco = _mujoco()
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "model.xml"
        mujoco.mj_saveLastXML(str(path), model)
        return path.read_text()


@functools.partial(jax.jit, static_argnums=0)
def _reference(reference, t):
    return reference(t)


class MujocoArm:
    """A MuJoCo model as the plant of the step-wise API (the module doc).

    Args:
      model: the ``mujoco.MjModel`` of the true robot (its first n joints are the chain's).
      estimate: the controller's :class:`~jilc.Robot` (Ahat of (3.1)).
      gains: the run's :class:`~jilc.Gains` (Kp, Kv are the feedback's).
      substeps: MuJoCo steps (controller updates) per learner sample.
      **options: dt, T, reference (as :func:`jilc.run_ilc`'s).
    """

    def __init__(self, model, estimate, gains, substeps: int = 1, **options):
        mujoco = _mujoco()
        with jax.enable_x64(True):
            batch = prepare(estimate, estimate, gains, "ilc", substeps=substeps, disturbance_scale=0.0, **options)
        st = self.st = batch.st
        self.model, self.data = model, mujoco.MjData(model)
        model.opt.timestep = st.dt_eff / st.substeps
        self.est = model_of_robot(estimate)
        self.est_data = mujoco.MjData(self.est)
        n = st.n
        h = st.dt_eff / st.substeps
        t = np.arange(st.N * st.substeps + 1) * h
        with jax.enable_x64(True):
            self.ref = [np.asarray(x, dtype=np.float64) for x in _reference(st.reference, t)]  # q_d, q'_d, q''_d
        self.Kp, self.Kv = (np.asarray(g, dtype=np.float64)[0] for g in (batch.gains.Kp, batch.gains.Kv))
        self._M = np.zeros((self.est.nv, self.est.nv))

    def Ahat(self, y) -> np.ndarray:
        """(n, n) the estimate's inertia matrix at y (MuJoCo's ``mj_fullM`` of its model)."""
        mujoco = _mujoco()
        self.est_data.qpos[:] = y
        mujoco.mj_kinematics(self.est, self.est_data)
        mujoco.mj_comPos(self.est, self.est_data)
        mujoco.mj_crb(self.est, self.est_data)
        mujoco.mj_fullM(self.est, self.est_data, self._M)
        return self._M

    def u_fb(self, s: int, y, yd) -> np.ndarray:
        """The feedback (3.1) at MuJoCo step ``s`` from the measured y, y': the matrix form of
        ``components/feedback.py``'s ComputedTorque (tests/test_mujoco.py compares them)."""
        q_d, qd_d, qdd_d = (r[s] for r in self.ref)
        return self.Ahat(y) @ (qdd_d + self.Kv @ (qd_d - yd) + self.Kp @ (q_d - y))

    def run(self, u, learner: Learner | None = None) -> Trial:
        """One trial under u_k (N + 1, n); stopped at the first sample ``learner``'s
        monitor flags (None: run to T)."""
        mujoco = _mujoco()
        st, m, d = self.st, self.model, self.data
        n, S = st.n, st.substeps
        mujoco.mj_resetData(m, d)
        d.qpos[:n], d.qvel[:n] = self.ref[0][0], self.ref[1][0]  # x(0) = x_d(0) (3.4)
        rows, stop = [], None
        for j in range(st.N + 1):
            y, yd = d.qpos[:n].copy(), d.qvel[:n].copy()
            d.qfrc_applied[:n] = u[j] + self.u_fb(j * S, y, yd)
            mujoco.mj_forward(m, d)
            rows.append((y, yd, d.qacc[:n].copy()))
            if learner is not None and monitor(learner, j, y):
                stop = j
                break
            if j == st.N:
                break
            for s in range(S):
                if s:
                    d.qfrc_applied[:n] = u[j] + self.u_fb(j * S + s, d.qpos[:n], d.qvel[:n])
                mujoco.mj_step(m, d)
        y, yd, ydd = (np.array(x) for x in zip(*rows))
        return Trial(t=np.arange(len(rows)) * st.dt_eff, q=y, qd=yd, qdd=ydd, stop=stop)


def learn(arm, learner: Learner, max_iterations: int) -> tuple:
    """Trials on ``arm`` (a :class:`MujocoArm` or any ``run(u, learner) -> Trial``), each
    followed by :func:`jilc.stepwise.update`, until the goal, a divergence or
    ``max_iterations`` trials: (the last learner, the trials' reports)."""
    from .learner import update

    reports = []
    for _ in range(max_iterations):
        learner = update(learner, arm.run(learner.u, learner))
        reports.append(learner.last)
        if learner.converged or learner.diverged:
            break
    return learner, reports
