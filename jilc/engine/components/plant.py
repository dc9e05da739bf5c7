"""The plant: the true robot's dynamics (2.1) and where the disturbance eta (3.7) enters.

The plant's static kind holds the fields of the true robot that every run shares
(constants folded into the code) and the disturbance placements present in the
batch; its per-run parameters are the robot's fields that differ between runs
(model variants) and the disturbance's scale and placement
(docs/model.md#2-assumptions-where-the-paper-is-silent). A torque disturbance is
added to the command; an acceleration one is the torque A(q) eta, so q'' gains eta
itself; an output one is the sensor's (:mod:`.sensor`).

The rigid-body plant gives the closed loop A(q), the bias forces and friction, and
the closed loop solves (2.1) for q''. A plant kind with ``direct = True`` computes
q'' itself from (q, q', the joint torque) (:meth:`Plant.accelerations`; MJX's
forward dynamics, :mod:`.mjx_plant`); :data:`PLANTS` names such kinds, and
``run_ilc(plant=...)`` takes a name or a kind.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...model import closed_form as cf
from ...model import dynamics as dyn
from ...model.robot import Robot
from .registry import Registry

__all__ = ["PLACEMENTS", "TORQUE", "ACCELERATION", "OUTPUT", "Frozen", "Plant", "DisturbanceParams",
           "PlantParams", "placed", "scaled_disturbance", "forces", "PLANTS", "register_plant"]

# Where the disturbance eta (3.7) enters: a joint torque added to u, an acceleration
# (the torque A(q) eta), or an offset of the measured output (y = q + eta).
PLACEMENTS = ("torque", "acceleration", "output")
TORQUE, ACCELERATION, OUTPUT = 0, 1, 2


class Frozen:
    """A robot as a hashable compile-time constant (its parameters fold into the code).

    Fields that differ between the runs of a batch are None here; they travel as
    array leaves (``PlantParams.robot`` and the estimate's) instead.
    """

    def __init__(self, robot: Robot):
        self.robot = Robot(*[None if x is None else np.asarray(x, dtype=np.float64) for x in robot])
        self._key = tuple(None if x is None else (x.shape, x.tobytes()) for x in self.robot)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Frozen) and self._key == other._key


@dataclasses.dataclass(frozen=True)
class Plant:
    """The plant's static kind: the true robot's shared fields, the placements present."""

    robot: Frozen
    placements: tuple = (TORQUE,)  # the disturbance placements present in the batch (codes)
    closed_form: bool = False  # robot and estimate have the paper arm's structure (model/closed_form.py)

    direct = False  # q'' from accelerations() (not a field: the rigid-body plant solves (2.1) in the closed loop)

    def bind(self, base: "Plant", estimate_closed_form: bool, n: int) -> "Plant":
        """This kind for a batch whose rigid-body plant would be ``base`` (its robot and
        placements); ``estimate_closed_form``: the estimate has the paper arm's structure."""
        return base

    def accelerations(self, q, qd, tau) -> list:
        """q'' (n x (B,)) under the joint torque ``tau`` (n x (B,)), for a ``direct`` kind."""
        raise NotImplementedError


class DisturbanceParams(NamedTuple):
    """Per-run disturbance parameters (batch axis last)."""

    scale: jax.Array  # (B,) factor >= 0 on eta of (3.7)
    placement: jax.Array  # (B,) int32 index into PLACEMENTS


class PlantParams(NamedTuple):
    """Per-run plant parameters (batch axis last)."""

    robot: dict  # the true robot's per-run fields (model variants), batch axis last
    disturbance: DisturbanceParams


def placed(plant: Plant, d: DisturbanceParams, code: int, x: list):
    """The part of the scaled disturbance terms ``x`` that enters at ``code``; None if no
    run of the batch places it there (then nothing is computed)."""
    if code not in plant.placements:
        return None
    if plant.placements == (code,):
        return x
    return [jnp.where(d.placement == code, xi, 0.0) for xi in x]


def scaled_disturbance(d: DisturbanceParams, eta_t: list) -> list:
    """scale eta(t), per joint."""
    return [d.scale * x for x in eta_t]


def forces(plant: Plant, robot: Robot, q, qd, trig, chain=None) -> tuple:
    """(A(q), the bias forces c(q, q') + g(q), friction) of the true robot, nested entries
    of (B,) arrays; ``chain`` its kinematics where the caller computed them (the generic
    chain; the paper arm's structure uses its closed form)."""
    if plant.closed_form:
        # the constants are derived in every stage: for model variants XLA then fuses
        # their arithmetic into the stage instead of reading them as arrays
        arm = cf.arm_terms(cf.constants(robot), trig[1], trig[2])
        A, bias = cf.mass_matrix_entries(arm), cf.bias_entries(arm, qd)
    else:
        chain = dyn.chain_kinematics(robot, q, trig) if chain is None else chain
        A = dyn.mass_matrix_entries(robot, chain)
        bias = dyn.rnea_entries(robot, chain, qd, None, gravity=True)
    return A, bias, dyn.friction_entries(robot, qd)


# Named plant kinds for run_ilc(plant=...); None there is the rigid-body plant of ``robot``.
PLANTS = Registry("plant", "plant")
register_plant = PLANTS.register
