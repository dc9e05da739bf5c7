"""The robot as data: a serial chain of revolute joints (docs/model.md#1-robot, paper Table 1).

A :class:`Robot` is an immutable pytree of arrays, so that it can be passed through
``jit``/``vmap`` like any other argument and swept over (e.g. estimate errors). The
number of joints ``n`` is fixed by the arrays' shapes.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

__all__ = [
    "Robot",
    "cylinder_inertia",
    "paper_robot",
    "paper_estimate",
    "validate_robot",
    "PAPER_AXES",
    "PAPER_LINKS",
    "PAPER_MASSES",
    "DEFAULT_RADIUS",
    "DEFAULT_ESTIMATE_MASS_SCALE",
]


class Robot(NamedTuple):
    """Parameters of an n-joint revolute chain.

    Frames: link i's body frame coincides with the world frame at q = 0.
    """

    axes: np.ndarray  # (n, 3) unit joint axis e_i in link i's frame
    links: np.ndarray  # (n, 3) rho_i, joint i -> joint i+1 [m]
    masses: np.ndarray  # (n,) link mass m_i [kg]
    coms: np.ndarray  # (n, 3) centre of mass of link i, from joint i [m]
    inertias: np.ndarray  # (n, 3, 3) inertia of link i about its COM [kg m^2]
    gravity: np.ndarray  # (3,) gravity acceleration [m/s^2]
    viscous: np.ndarray  # (n,) viscous friction [N m s/rad]
    coulomb: np.ndarray  # (n,) dry friction torque [N m]

    @property
    def n(self) -> int:
        """Number of joints (a Python int: it fixes shapes)."""
        return int(np.shape(self.masses)[-1])


# Paper Table 1.
PAPER_AXES = ((0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (-1.0, 0.0, 0.0))
PAPER_LINKS = ((0.0, 0.0, 0.15), (0.0, 0.0, 0.5), (0.0, 0.35, 0.0))
PAPER_MASSES = (0.15, 0.5, 0.35)

# Assumptions where the paper is silent (docs/model.md#2-assumptions-where-the-paper-is-silent).
DEFAULT_RADIUS = 0.02  # [m] radius of every homogeneous cylindrical link
# The estimated robot (whose inertia matrix is Ahat) has the same geometry and
# each link's mass (and so its inertia) scaled by these factors. A common factor
# s gives Ahat = s A, so I - Ahat A^-1 = (1 - s) I for every q and rho of (2.4) is
# |1 - s|: s = 1.9282 (every mass over-estimated by 92.82 %) reproduces the
# paper's rho = 0.9282 (eq. 3.5). Of the estimates with that rho it is the one
# that matches the paper's gain set 1 best (BEA 18 vs 19, CO 12 vs 13 iterations).
DEFAULT_ESTIMATE_MASS_SCALE = (1.9282, 1.9282, 1.9282)


def cylinder_inertia(mass, link, radius) -> np.ndarray:
    """Inertia about the COM of a homogeneous solid cylinder along ``link``.

    Args:
      mass: (), kg.
      link: (3,), the cylinder's axis vector; its norm is the length [m].
      radius: (), m.

    Returns:
      (3, 3) inertia tensor [kg m^2].
    """
    link = np.asarray(link, dtype=np.float64)
    length = float(np.linalg.norm(link))
    d = link / length if length > 0 else np.array([0.0, 0.0, 1.0])
    axial = 0.5 * mass * radius**2
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    ddT = np.outer(d, d)
    return transverse * (np.eye(3) - ddT) + axial * ddT


def _chain(axes, links, masses, radius, gravity, viscous, coulomb, name) -> Robot:
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"{name}.radius: must be a finite number > 0, got {radius}")
    axes = np.asarray(axes, dtype=np.float64)
    links = np.asarray(links, dtype=np.float64)
    masses = np.asarray(masses, dtype=np.float64)
    n = masses.shape[0]
    inertias = np.stack(
        [cylinder_inertia(masses[i], links[i], radius) for i in range(n)]
    )
    return Robot(
        axes=axes,
        links=links,
        masses=masses,
        coms=0.5 * links,
        inertias=inertias,
        gravity=np.asarray(gravity, dtype=np.float64),
        viscous=np.broadcast_to(np.asarray(viscous, dtype=np.float64), (n,)).copy(),
        coulomb=np.broadcast_to(np.asarray(coulomb, dtype=np.float64), (n,)).copy(),
    )


def paper_robot(
    radius: float = DEFAULT_RADIUS,
    *,
    masses: Sequence[float] = PAPER_MASSES,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    viscous: float | Sequence[float] = 0.0,
    coulomb: float | Sequence[float] = 0.0,
) -> Robot:
    """The paper's 3-DOF arm (Table 1) with homogeneous cylindrical links.

    Args:
      radius: link radius r > 0 [m] (the paper gives none, docs/model.md#2-assumptions-where-the-paper-is-silent; r = 0 makes A(q)
        singular).
      masses: (3,) link masses [kg].
      gravity: (3,) gravity vector [m/s^2].
      viscous, coulomb: friction coefficients, scalar or (3,).
    """
    robot = _chain(
        PAPER_AXES, PAPER_LINKS, masses, radius, gravity, viscous, coulomb, "robot"
    )
    validate_robot(robot, name="robot")
    return robot


def paper_estimate(
    radius: float = DEFAULT_RADIUS,
    mass_scale: Sequence[float] = DEFAULT_ESTIMATE_MASS_SCALE,
    **kwargs,
) -> Robot:
    """The estimated arm whose inertia matrix is Ahat(q) (docs/model.md#7-the-estimate-and-the-convergence-factor-rho).

    Same geometry as :func:`paper_robot`; link i's mass, and with it its inertia,
    is the paper's mass times ``mass_scale[i]``.
    """
    masses = np.asarray(PAPER_MASSES) * np.asarray(mass_scale, dtype=np.float64)
    robot = _chain(
        PAPER_AXES,
        PAPER_LINKS,
        masses,
        radius,
        kwargs.pop("gravity", (0.0, 0.0, -9.81)),
        kwargs.pop("viscous", 0.0),
        kwargs.pop("coulomb", 0.0),
        "estimate",
    )
    if kwargs:
        raise TypeError(f"paper_estimate: unknown argument(s) {sorted(kwargs)}")
    validate_robot(robot, name="estimate")
    return robot


def validate_robot(robot: Robot, name: str = "robot") -> None:
    """Raise ``ValueError`` with a one-line message naming the bad field.

    Checks shapes, finiteness, unit-able axes, positive masses and positive-definite
    inertias.
    """
    masses = np.asarray(robot.masses)
    if masses.ndim != 1:
        raise ValueError(f"{name}.masses: expected shape (n,), got {masses.shape}")
    n = masses.shape[0]
    shapes = {
        "axes": (n, 3),
        "links": (n, 3),
        "masses": (n,),
        "coms": (n, 3),
        "inertias": (n, 3, 3),
        "gravity": (3,),
        "viscous": (n,),
        "coulomb": (n,),
    }
    for field, shape in shapes.items():
        value = np.asarray(getattr(robot, field))
        if value.shape != shape:
            raise ValueError(f"{name}.{field}: expected shape {shape}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name}.{field}: non-finite value {value.tolist()}")
    norms = np.linalg.norm(np.asarray(robot.axes), axis=-1)
    for i, norm in enumerate(norms):
        if abs(norm - 1.0) > 1e-9:
            raise ValueError(
                f"{name}.axes[{i}]: must be a unit vector, got norm {norm:.6g}"
            )
    for i, m in enumerate(masses):
        if not m > 0:
            raise ValueError(f"{name}.masses[{i}]: must be > 0, got {m}")
    for i, inertia in enumerate(np.asarray(robot.inertias)):
        if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
            raise ValueError(f"{name}.inertias[{i}]: not symmetric: {inertia.tolist()}")
        eig = np.linalg.eigvalsh(inertia)
        if not eig.min() > 0:
            raise ValueError(
                f"{name}.inertias[{i}]: not positive definite (eigenvalues {eig.tolist()})"
            )
    for field in ("viscous", "coulomb"):
        value = np.asarray(getattr(robot, field))
        if np.any(value < 0):
            raise ValueError(f"{name}.{field}: must be >= 0, got {value.tolist()}")
