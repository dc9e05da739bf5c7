"""Helpers shared by the test modules: Pinocchio's copy of a chain and random chains.

Import them as ``from tests.helpers import ...`` (``tests`` is a package, so pytest
puts the repository root on ``sys.path``, from the root and for a single file alike).
Pinocchio is imported lazily, by :func:`pinocchio_model` only, so that modules that
need just the random chains do not depend on it.
"""

from __future__ import annotations

import numpy as np

import jilc

__all__ = ["pinocchio_model", "friction_torque", "random_robot"]


def pinocchio_model(robot: jilc.Robot):
    """The chain of ``robot`` as a Pinocchio model (no friction: Pinocchio has none).

    Joint i is a revolute joint about axes[i] placed on joint i-1 at links[i-1]
    (identity for the first), so that at q = 0 every joint frame has world axes and
    sits at the joint's position, as link i's frame does in docs/model.md section 1.
    The link's mass, centre of mass and inertia are appended to its joint's body.
    """
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for i in range(robot.n):
        if i == 0:
            placement = pin.SE3.Identity()
        else:
            placement = pin.SE3(np.eye(3), np.asarray(robot.links[i - 1], dtype=np.float64))
        joint = pin.JointModelRevoluteUnaligned(*np.asarray(robot.axes[i], dtype=np.float64))
        parent = model.addJoint(parent, joint, placement, f"joint{i + 1}")
        inertia = pin.Inertia(
            float(robot.masses[i]),
            np.asarray(robot.coms[i], dtype=np.float64),
            np.asarray(robot.inertias[i], dtype=np.float64),
        )
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.gravity.linear = np.asarray(robot.gravity, dtype=np.float64)
    return model


def friction_torque(robot: jilc.Robot, qd: np.ndarray) -> np.ndarray:
    """viscous * q' + coulomb * sign(q'): what Pinocchio's RNEA/ABA leave out."""
    return np.asarray(robot.viscous) * qd + np.asarray(robot.coulomb) * np.sign(qd)


def _unit(rng, size=None):
    v = rng.normal(size=(size, 3) if size else 3)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_robot(seed: int, n: int, *, gravity=(0.0, 0.0, -9.81)) -> jilc.Robot:
    """A random n-joint chain with friction, from numpy's default_rng(seed).

    Unit axes in random directions, links of 0.1-1 m, masses of 0.1-2 kg, centres
    of mass along the link with an off-axis offset, and rotated inertia tensors that
    satisfy the triangle inequality (a physical mass distribution). ``gravity`` does
    not change the random draws.
    """
    rng = np.random.default_rng(seed)
    axes = _unit(rng, n)
    links = _unit(rng, n) * rng.uniform(0.1, 1.0, size=(n, 1))
    masses = rng.uniform(0.1, 2.0, size=n)
    # COM somewhere along the link, plus an off-axis offset
    coms = rng.uniform(0.2, 0.8, size=(n, 1)) * links + rng.normal(0.0, 0.05, size=(n, 3))
    inertias = []
    for i in range(n):
        # principal moments from positive second moments of a mass distribution
        # (Ixx = m (s_y + s_z) etc.), so they satisfy the triangle inequality
        s = rng.uniform(0.002, 0.05, size=3)
        principal = masses[i] * np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia = rot @ np.diag(principal) @ rot.T
        inertias.append(0.5 * (inertia + inertia.T))
    robot = jilc.Robot(
        axes=axes.astype(np.float64),
        links=links.astype(np.float64),
        masses=masses.astype(np.float64),
        coms=coms.astype(np.float64),
        inertias=np.stack(inertias).astype(np.float64),
        gravity=np.asarray(gravity, dtype=np.float64),
        viscous=rng.uniform(0.05, 1.0, size=n),
        coulomb=rng.uniform(0.05, 0.5, size=n),
    )
    jilc.validate_robot(robot)
    return robot
