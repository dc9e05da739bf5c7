"""The unknowns of the paper as a search space, and drawing model variants from it.

The paper does not give the link inertias, how its estimate was built (only
rho = 0.9282), the CO bounds, or where the disturbance enters
(docs/model.md#2-assumptions-where-the-paper-is-silent). A :class:`Space` holds a
range for each; :func:`draw` samples V variants, :func:`perturb` samples around
given ones (the refining stage), and :func:`models` turns variants into the batched
robots, estimates and per-run settings the engine runs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from ..engine.batch import PLACEMENTS, default_bounds
from ..model.robot import paper_robot, stack_robots
from ..model.variants import rho_on_grid, scale_to_rho, with_link_errors

__all__ = ["Range", "Space", "Variants", "draw", "discrete", "perturb", "models", "UNKNOWNS", "ERRORS"]


@dataclasses.dataclass(frozen=True)
class Range:
    """A closed interval of one unknown; ``log`` samples it log-uniformly."""

    low: float
    high: float
    log: bool = False

    def check(self, key: str) -> None:
        """One-line ValueError naming ``key`` for an empty, inverted or non-finite range."""
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError(f"{key}: range bounds must be finite, got [{self.low}, {self.high}]")
        if self.low > self.high:
            raise ValueError(f"{key}: the range [{self.low}, {self.high}] is empty (low > high)")
        if self.log and self.low <= 0:
            raise ValueError(f"{key}: a log range needs low > 0, got [{self.low}, {self.high}]")

    @property
    def fixed(self) -> bool:
        """True for a range of one value (a given, not an unknown)."""
        return self.low == self.high

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
        if self.fixed:
            return np.full(shape, float(self.low))
        if self.log:
            return np.exp(rng.uniform(math.log(self.low), math.log(self.high), shape))
        return rng.uniform(self.low, self.high, shape)

    def clip(self, x):
        return np.clip(x, self.low, self.high)


@dataclasses.dataclass(frozen=True)
class Space:
    """Ranges of the unknowns (every one a config key under ``calibration.space``)."""

    radius: Range = Range(0.005, 0.06, log=True)  # [m] link radius of the true robot
    mass_error: Range = Range(0.3, 3.0, log=True)  # estimate's mass factor, per link
    com_error: Range = Range(0.6, 1.4)  # estimate's COM factor, per link
    inertia_error: Range = Range(0.3, 3.0, log=True)  # estimate's inertia factor, per link
    co_margin: Range = Range(0.1, 0.5)  # [rad] Q_max = max_t |q_d| + margin
    placements: tuple = PLACEMENTS  # where the disturbance enters
    scale: Range = Range(1.0, 1.0)  # disturbance scale (torque and acceleration): (3.7) as given
    output_scale: Range = Range(1.0, 1.0)  # disturbance scale as an output offset: (3.7) as given
    target_rho: float | None = 0.9282  # estimates scaled to this rho (None: as drawn)
    errors: str = "per_link"  # which links the estimate's errors touch (ERRORS)
    inertia_with_mass: bool = False  # each link's inertia factor is its mass factor (a density error)

    def check(self) -> None:
        for f in ("radius", "mass_error", "com_error", "inertia_error", "co_margin", "scale", "output_scale"):
            getattr(self, f).check(f"calibration.space.{f}")
        if not self.placements or any(p not in PLACEMENTS for p in self.placements):
            raise ValueError(f"calibration.space.placements: expected a non-empty list of {list(PLACEMENTS)}, "
                             f"got {list(self.placements)}")
        if self.errors not in ERRORS:
            raise ValueError(f"calibration.space.errors: expected one of {list(ERRORS)}, got {self.errors!r}")
        if self.target_rho is not None and not 0.0 < self.target_rho < 1.0:
            raise ValueError(f"calibration.space.target_rho: must be in (0, 1) or null, got {self.target_rho!r}")


# How the estimate's per-link errors are drawn: one factor for every link, one drawn
# link with errors (the others exact), or each link its own factors.
ERRORS = ("uniform", "one_link", "per_link")

# The columns of a variant (per link: one column per joint).
UNKNOWNS = ("radius", "mass_error", "com_error", "inertia_error", "co_margin", "placement", "scale")


class Variants(NamedTuple):
    """V model variants (n links)."""

    radius: np.ndarray  # (V,)
    mass_error: np.ndarray  # (V, n) factors of the estimate, before scaling to the target rho
    com_error: np.ndarray  # (V, n)
    inertia_error: np.ndarray  # (V, n)
    co_margin: np.ndarray  # (V,)
    placement: np.ndarray  # (V,) int, index into PLACEMENTS
    scale: np.ndarray  # (V,)

    def take(self, idx) -> "Variants":
        return Variants(*[np.asarray(x)[idx] for x in self])

    @staticmethod
    def concat(parts) -> "Variants":
        return Variants(*[np.concatenate(xs) for xs in zip(*parts)])


def _scale(space: Space, rng, placement) -> np.ndarray:
    out = space.scale.sample(rng, placement.shape)
    return np.where(placement == PLACEMENTS.index("output"), space.output_scale.sample(rng, placement.shape), out)


def _tie(space: Space, v: Variants, exact=None) -> Variants:
    """``v`` with the space's ties applied: ``exact`` (V, n) bool marks links without
    errors (factors 1); ``uniform`` copies link 1's factors to every link;
    ``inertia_with_mass`` sets the inertia factors to the mass factors."""
    m, c, i = v.mass_error, v.com_error, v.inertia_error
    if space.errors == "uniform":
        m, c, i = (np.repeat(x[:, :1], x.shape[1], axis=1) for x in (m, c, i))
    if exact is not None:
        m, c, i = (np.where(exact, 1.0, x) for x in (m, c, i))
    if space.inertia_with_mass:
        i = m
    return v._replace(mass_error=m, com_error=c, inertia_error=i)


def _exact_links(space: Space, rng, count: int, n: int):
    """(count, n) bool: the links without errors (``one_link``: all but one drawn link)."""
    if space.errors != "one_link":
        return None
    return np.arange(n)[None, :] != rng.integers(0, n, count)[:, None]


def draw(space: Space, count: int, rng: np.random.Generator, n: int = 3) -> Variants:
    """``count`` variants drawn uniformly (log-uniformly for log ranges) from ``space``."""
    placement = rng.choice([PLACEMENTS.index(p) for p in space.placements], size=count)
    v = Variants(
        radius=space.radius.sample(rng, count),
        mass_error=space.mass_error.sample(rng, (count, n)),
        com_error=space.com_error.sample(rng, (count, n)),
        inertia_error=space.inertia_error.sample(rng, (count, n)),
        co_margin=space.co_margin.sample(rng, count),
        placement=placement,
        scale=_scale(space, rng, placement),
    )
    return _tie(space, v, _exact_links(space, rng, count, n))


def discrete(space: Space, n: int = 3) -> Variants:
    """Every variant of a space whose only unknowns are discrete: the placement and, after
    the scaling to the target rho, the link with errors (``one_link``) and whether its
    factors lie above or below 1. Fixed ranges give their value; a free mass range its
    ends (the other ranges must be fixed)."""
    free = [f for f in ("radius", "com_error", "inertia_error", "co_margin", "scale", "output_scale")
            if not getattr(space, f).fixed and not (f == "inertia_error" and space.inertia_with_mass)]
    if free:
        raise ValueError(f"calibration.space.{free[0]}: a discrete family needs it fixed, got {getattr(space, free[0])}")
    links = range(n) if space.errors == "one_link" else [None]
    rows = [(p, link, m) for p in space.placements for link in links
            for m in (space.mass_error.low, space.mass_error.high)]
    V = len(rows)
    placement = np.asarray([PLACEMENTS.index(p) for p, _, _ in rows])
    exact = None if space.errors != "one_link" else np.arange(n)[None, :] != np.asarray([r[1] for r in rows])[:, None]
    full = lambda r: np.full((V, n), float(r.low))
    v = Variants(radius=np.full(V, float(space.radius.low)),
                 mass_error=np.repeat(np.asarray([m for _, _, m in rows], float)[:, None], n, axis=1),
                 com_error=full(space.com_error), inertia_error=full(space.inertia_error),
                 co_margin=np.full(V, float(space.co_margin.low)), placement=placement,
                 scale=np.where(placement == PLACEMENTS.index("output"), float(space.output_scale.low),
                                float(space.scale.low)))
    return _tie(space, v, exact)


def perturb(space: Space, around: Variants, per: int, spread: float, rng: np.random.Generator) -> Variants:
    """``per`` variants around each of ``around``: log-normal steps of relative size
    ``spread`` on every continuous unknown (clipped to the space), same placement."""
    base = around.take(np.repeat(np.arange(len(around.radius)), per))
    V, n = base.mass_error.shape

    def step(x, shape):
        return x * np.exp(spread * rng.standard_normal(shape))

    stepped = Variants(
        radius=space.radius.clip(step(base.radius, V)),
        mass_error=space.mass_error.clip(step(base.mass_error, (V, n))),
        com_error=space.com_error.clip(step(base.com_error, (V, n))),
        inertia_error=space.inertia_error.clip(step(base.inertia_error, (V, n))),
        co_margin=space.co_margin.clip(step(base.co_margin, V)),
        placement=base.placement,
        scale=np.where(base.placement == PLACEMENTS.index("output"), space.output_scale.clip(step(base.scale, V)),
                       space.scale.clip(step(base.scale, V))),
    )
    exact = (base.mass_error == 1.0) & (base.com_error == 1.0) if space.errors == "one_link" else None
    return _tie(space, stepped, exact)


class Models(NamedTuple):
    """What the engine needs for V variants (batched robots of V)."""

    robot: object  # Robot, fields (V, ...)
    estimate: object  # Robot, fields (V, ...)
    rho: np.ndarray  # (V,) grid rho of each variant
    reached: np.ndarray  # (V,) bool: the estimate reaches the target rho
    q_min: np.ndarray  # (V, n) CO box
    q_max: np.ndarray  # (V, n)

    def factors(self) -> np.ndarray:
        """(V, 3, n): the estimate's final mass, COM and inertia factor of each link
        (after the scaling to the target rho), relative to the true robot."""
        r, e = self.robot, self.estimate
        return np.stack([e.masses / r.masses,
                         np.linalg.norm(e.coms, axis=-1) / np.linalg.norm(r.coms, axis=-1),
                         np.trace(e.inertias, axis1=-2, axis2=-1) / np.trace(r.inertias, axis1=-2, axis2=-1)],
                        axis=1)


def models(space: Space, v: Variants, T: float = 2 * math.pi) -> Models:
    """The true robots, the estimates (scaled to ``space.target_rho`` if set) and the CO
    boxes of the variants ``v``."""
    robot = stack_robots([paper_robot(float(r)) for r in v.radius])
    errors = dict(mass_scale=v.mass_error, com_scale=v.com_error, inertia_scale=v.inertia_error)
    if space.target_rho is None:
        estimate = with_link_errors(robot, **errors)
        rho, reached = rho_on_grid(robot, estimate), np.ones(len(v.radius), bool)
    else:
        estimate, rho, reached = scale_to_rho(robot, space.target_rho, **errors)
    q_min, q_max = default_bounds(v.co_margin, T)
    return Models(robot, estimate, rho, reached, q_min, q_max)
