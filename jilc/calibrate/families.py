"""The parsimony ladder: nested model families with an increasing number of free unknowns.

Every family keeps the paper's givens: rho = 0.9282 (the estimate's errors are scaled
to it) and the disturbance (3.7) at its own amplitude, in one of the places it may
enter (the placement, a discrete unknown of every family). A family frees the
unknowns of the one before it and more (docs/calibration.md):

====================  =========================================================  =====
family                what is free (the rest at the first guess)                  free
====================  =========================================================  =====
uniform_mass          one factor on every link's mass and inertia (its side of 1)    0
one_link_mass         one link's mass and inertia factor (which link, its side)      0
per_link_mass         each link's mass and inertia factor                            2
per_link_inertial     + each link's COM factor and its own inertia factor            8
radius                + the link radius                                              9
co_margin             + the CO margin                                               10
====================  =========================================================  =====

"free" counts the continuous unknowns less the one that the scaling to rho fixes.
The first guess: radius 0.02 m, COM at mid-link, CO margin eps = 0.3
(docs/model.md#2-assumptions-where-the-paper-is-silent). ``RELAXATIONS`` are the
families that give up a given (the disturbance's amplitude); their results are
reported apart and never chosen as the default.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from .space import Range, Space

__all__ = ["Family", "FAMILIES", "RELAXATIONS", "family"]

FIRST_RADIUS = 0.02  # [m] the first guess's link radius
FIRST_MARGIN = 0.3  # [rad] the first guess's CO margin (eps)
ONE = Range(1.0, 1.0)


class Family(NamedTuple):
    """A model family: its name, the space it draws from and its count of free unknowns."""

    name: str
    space: Space
    free: int  # continuous unknowns less the one the scaling to rho fixes
    discrete: bool  # only discrete unknowns: every variant is run (space.discrete)
    relaxation: bool = False  # gives up one of the paper's givens


_BASE = Space(radius=Range(FIRST_RADIUS, FIRST_RADIUS), com_error=ONE, inertia_error=ONE,
              co_margin=Range(FIRST_MARGIN, FIRST_MARGIN), inertia_with_mass=True)
_MASS = Range(0.5, 2.0, log=True)  # a discrete family runs its ends: the side of 1
_free = Space()  # the full ranges

FAMILIES = (
    Family("uniform_mass", dataclasses.replace(_BASE, mass_error=_MASS, errors="uniform"), 0, True),
    Family("one_link_mass", dataclasses.replace(_BASE, mass_error=_MASS, errors="one_link"), 0, True),
    Family("per_link_mass", dataclasses.replace(_BASE, mass_error=_free.mass_error), 2, False),
    Family("per_link_inertial", dataclasses.replace(_BASE, mass_error=_free.mass_error, com_error=_free.com_error,
                                                    inertia_error=_free.inertia_error, inertia_with_mass=False), 8, False),
)
FAMILIES += (
    Family("radius", dataclasses.replace(FAMILIES[-1].space, radius=_free.radius), 9, False),
)
FAMILIES += (
    Family("co_margin", dataclasses.replace(FAMILIES[-1].space, co_margin=_free.co_margin), 10, False),
)
RELAXATIONS = (
    Family("co_margin+amplitude", dataclasses.replace(FAMILIES[-1].space, scale=Range(0.5, 1.5),
                                                      output_scale=Range(0.005, 0.1, log=True)), 11, False, True),
)


def family(name: str) -> Family:
    """The family of ``name`` (one of FAMILIES or RELAXATIONS)."""
    for f in FAMILIES + RELAXATIONS:
        if f.name == name:
            return f
    raise ValueError(f"families: unknown name {name!r}; expected one of {[f.name for f in FAMILIES + RELAXATIONS]}")
