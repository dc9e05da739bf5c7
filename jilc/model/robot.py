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
    "stack_robots",
    "take_robot",
    "robot_batch_size",
    "FIELD_NDIM",
    "PAPER_AXES",
    "PAPER_LINKS",
    "PAPER_MASSES",
    "DEFAULT_RADIUS",
    "DEFAULT_ESTIMATE_MASS_SCALE",
]


class Robot(NamedTuple):
    """Parameters of an n-joint revolute chain (docs/model.md#1-robot).

    Frames: link i's body frame coincides with the world frame at q = 0. A batch of
    robots (model variants) puts a leading axis B in front of the fields that differ
    between its runs (:func:`stack_robots`).

    Attributes:
      axes: (n, 3) unit joint axis e_i in link i's frame.
      links: (n, 3) rho_i, the vector from joint i to joint i+1 [m].
      masses: (n,) link mass m_i [kg].
      coms: (n, 3) centre of mass of link i, from joint i [m].
      inertias: (n, 3, 3) inertia of link i about its centre of mass [kg m^2].
      gravity: (3,) gravity acceleration [m/s^2].
      viscous: (n,) viscous friction [N m s/rad].
      coulomb: (n,) dry friction torque [N m].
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
    axes = np.asarray(axes, dtype=np.float64)
    links = np.asarray(links, dtype=np.float64)
    masses = np.asarray(masses, dtype=np.float64)
    n = masses.shape[0]
    r = np.asarray(radius, dtype=np.float64)
    if r.shape not in ((), (n,)) or not (np.all(np.isfinite(r)) and np.all(r > 0)):
        raise ValueError(f"{name}.radius: must be a finite number > 0 (or one per link), got {r.tolist()}")
    r = np.broadcast_to(r, (n,))
    inertias = np.stack(
        [cylinder_inertia(masses[i], links[i], float(r[i])) for i in range(n)]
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
    radius: float | Sequence[float] = DEFAULT_RADIUS,
    *,
    masses: Sequence[float] = PAPER_MASSES,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    viscous: float | Sequence[float] = 0.0,
    coulomb: float | Sequence[float] = 0.0,
) -> Robot:
    """The paper's 3-DOF arm (Table 1) with homogeneous cylindrical links.

    Args:
      radius: link radius r > 0 [m], one for every link or (3,) (the paper gives none,
        docs/model.md#2-assumptions-where-the-paper-is-silent; r = 0 makes A(q) singular).
      masses: (3,) link masses [kg].
      gravity: (3,) gravity vector [m/s^2].
      viscous, coulomb: friction coefficients, scalar or (3,).

    Returns:
      The :class:`Robot` (checked by :func:`validate_robot`).
    """
    robot = _chain(
        PAPER_AXES, PAPER_LINKS, masses, radius, gravity, viscous, coulomb, "robot"
    )
    validate_robot(robot, name="robot")
    return robot


def paper_estimate(
    radius: float | Sequence[float] = DEFAULT_RADIUS,
    mass_scale: Sequence[float] = DEFAULT_ESTIMATE_MASS_SCALE,
    com_scale: float | Sequence[float] = 1.0,
    inertia_scale: float | Sequence[float] | None = None,
    **kwargs,
) -> Robot:
    """The estimated arm whose inertia matrix is Ahat(q) (docs/model.md#7-the-estimate-and-the-convergence-factor-rho).

    The geometry of :func:`paper_robot` with link radius ``radius``, and per-link
    errors: link i's mass is the paper's times ``mass_scale[i]``, its centre of mass
    (from joint i) x ``com_scale[i]``, and its inertia about the COM x
    ``inertia_scale[i]``; ``inertia_scale=None`` scales the inertia with the mass
    (the cylinder of the estimated mass).

    Args:
      radius: link radius r > 0 [m], one for every link or (3,).
      mass_scale: (3,) factors on the paper's link masses; default 1.9282 each (the
        first guess, rho = 0.9282).
      com_scale: factor on each centre of mass (from joint i), scalar or (3,).
      inertia_scale: factor on each inertia about its centre of mass, scalar or (3,);
        None scales it with the mass.
      **kwargs: ``gravity``, ``viscous``, ``coulomb`` as in :func:`paper_robot`.

    Returns:
      The estimate's :class:`Robot` (checked by :func:`validate_robot`).
    """
    masses = np.asarray(PAPER_MASSES) * np.asarray(mass_scale, dtype=np.float64)
    common = (kwargs.pop("gravity", (0.0, 0.0, -9.81)), kwargs.pop("viscous", 0.0), kwargs.pop("coulomb", 0.0))
    if kwargs:
        raise TypeError(f"paper_estimate: unknown argument(s) {sorted(kwargs)}")
    robot = _chain(PAPER_AXES, PAPER_LINKS, masses, radius, *common, "estimate")
    com = np.asarray(com_scale, dtype=np.float64)
    if np.any(com != 1.0):
        robot = robot._replace(coms=robot.coms * np.broadcast_to(com, masses.shape)[:, None])
    if inertia_scale is not None:
        base = _chain(PAPER_AXES, PAPER_LINKS, PAPER_MASSES, radius, *common, "estimate").inertias
        scale = np.broadcast_to(np.asarray(inertia_scale, dtype=np.float64), masses.shape)
        robot = robot._replace(inertias=base * scale[:, None, None])
    validate_robot(robot, name="estimate")
    return robot


# Dimensions of each field of one robot; a batch of robots (model variants) puts one
# leading axis B in front of every field that differs between its runs.
FIELD_NDIM = dict(axes=2, links=2, masses=1, coms=2, inertias=3, gravity=1, viscous=1, coulomb=1)


def robot_batch_size(robot: Robot) -> int:
    """B of a batch of robots (the leading axis of its batched fields), 1 for one robot."""
    sizes = {np.shape(getattr(robot, f))[0] for f, d in FIELD_NDIM.items() if np.ndim(getattr(robot, f)) == d + 1}
    if len(sizes) > 1:
        raise ValueError(f"robot: batched fields of different lengths {sorted(sizes)}")
    return sizes.pop() if sizes else 1


def stack_robots(robots) -> Robot:
    """One batched :class:`Robot` from a sequence of robots of the same n: every field
    gets a leading axis B (model variants of one batch).

    Args:
      robots: the B robots, one per run.

    Returns:
      A :class:`Robot` whose every field has a leading axis B.
    """
    robots = list(robots)
    if not robots:
        raise ValueError("stack_robots: need at least one robot")
    return Robot(*[np.stack([np.asarray(getattr(r, f), dtype=np.float64) for r in robots])
                   for f in Robot._fields])


def take_robot(robot: Robot, b: int) -> Robot:
    """Run b's robot of a batched :class:`Robot` (unbatched fields are shared)."""
    return Robot(*[np.asarray(getattr(robot, f))[b] if np.ndim(getattr(robot, f)) == d + 1
                   else np.asarray(getattr(robot, f)) for f, d in FIELD_NDIM.items()])


def validate_robot(robot: Robot, name: str = "robot") -> None:
    """Raise ``ValueError`` with a one-line message naming the bad field.

    Checks shapes, finiteness, unit axes, positive masses, symmetric positive-definite
    inertias and non-negative friction. A batch of robots (fields with a leading axis
    B) is checked run by run; the message then names the run, ``robot[b].masses[i]``.

    Args:
      robot: the :class:`Robot`, or a batch of robots.
      name: the name the message gives the robot (``estimate``, ...).

    Raises:
      ValueError: the first bad field, e.g. ``robot.masses[1]: must be > 0, got -0.5``.
    """
    B = robot_batch_size(robot)
    batched = any(np.ndim(getattr(robot, f)) == d + 1 for f, d in FIELD_NDIM.items())
    masses = np.asarray(robot.masses)
    if masses.ndim not in (1, 2):
        raise ValueError(f"{name}.masses: expected shape (n,) or (B, n), got {masses.shape}")
    n = masses.shape[-1]
    shapes = dict(axes=(n, 3), links=(n, 3), masses=(n,), coms=(n, 3), inertias=(n, 3, 3),
                  gravity=(3,), viscous=(n,), coulomb=(n,))
    fields = {}
    for field, shape in shapes.items():
        value = np.asarray(getattr(robot, field), dtype=np.float64)
        if value.shape not in (shape, (B,) + shape):
            raise ValueError(f"{name}.{field}: expected shape {shape}" + (f" or {(B,) + shape}" if batched else "")
                             + f", got {value.shape}")
        fields[field] = np.broadcast_to(value, (B,) + shape)
    label = (lambda b: f"{name}[{b}]") if batched else (lambda b: name)

    def first(bad, what):
        """Raise for the first (run, index...) where ``bad``; ``what(b, *index)`` words it."""
        if np.any(bad):
            b, *idx = (int(k) for k in np.argwhere(bad)[0])
            raise ValueError(f"{label(b)}{what(b, *idx)}")

    for field, value in fields.items():
        first(~np.isfinite(value).reshape(B, -1).all(axis=1),
              lambda b, field=field: f".{field}: non-finite value {fields[field][b].tolist()}")
    norms = np.linalg.norm(fields["axes"], axis=-1)
    first(np.abs(norms - 1.0) > 1e-9, lambda b, i: f".axes[{i}]: must be a unit vector, got norm {norms[b, i]:.6g}")
    m = fields["masses"]
    first(~(m > 0), lambda b, i: f".masses[{i}]: must be > 0, got {m[b, i]}")
    inertia = fields["inertias"]
    scale = np.maximum(1.0, np.abs(inertia).max(axis=(-2, -1)))
    asym = np.abs(inertia - np.swapaxes(inertia, -1, -2)).max(axis=(-2, -1)) > 1e-12 * scale
    first(asym, lambda b, i: f".inertias[{i}]: not symmetric: {inertia[b, i].tolist()}")
    eig = np.linalg.eigvalsh(inertia)
    first(~(eig.min(axis=-1) > 0),
          lambda b, i: f".inertias[{i}]: not positive definite (eigenvalues {eig[b, i].tolist()})")
    for field in ("viscous", "coulomb"):
        first(fields[field] < 0, lambda b, i, field=field: f".{field}: must be >= 0, got {fields[field][b].tolist()}")
