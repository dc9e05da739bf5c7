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

__all__ = ["Range", "Space", "Variants", "draw", "perturb", "models", "UNKNOWNS"]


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

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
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
    scale: Range = Range(0.5, 1.5)  # disturbance scale (torque and acceleration)
    output_scale: Range = Range(0.005, 0.1, log=True)  # disturbance scale as an output offset [rad]
    target_rho: float | None = 0.9282  # estimates scaled to this rho (None: as drawn)

    def check(self) -> None:
        for f in ("radius", "mass_error", "com_error", "inertia_error", "co_margin", "scale", "output_scale"):
            getattr(self, f).check(f"calibration.space.{f}")
        if not self.placements or any(p not in PLACEMENTS for p in self.placements):
            raise ValueError(f"calibration.space.placements: expected a non-empty list of {list(PLACEMENTS)}, "
                             f"got {list(self.placements)}")
        if self.target_rho is not None and not 0.0 < self.target_rho < 1.0:
            raise ValueError(f"calibration.space.target_rho: must be in (0, 1) or null, got {self.target_rho!r}")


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


def draw(space: Space, count: int, rng: np.random.Generator, n: int = 3) -> Variants:
    """``count`` variants drawn uniformly (log-uniformly for log ranges) from ``space``."""
    placement = rng.choice([PLACEMENTS.index(p) for p in space.placements], size=count)
    return Variants(
        radius=space.radius.sample(rng, count),
        mass_error=space.mass_error.sample(rng, (count, n)),
        com_error=space.com_error.sample(rng, (count, n)),
        inertia_error=space.inertia_error.sample(rng, (count, n)),
        co_margin=space.co_margin.sample(rng, count),
        placement=placement,
        scale=_scale(space, rng, placement),
    )


def perturb(space: Space, around: Variants, per: int, spread: float, rng: np.random.Generator) -> Variants:
    """``per`` variants around each of ``around``: log-normal steps of relative size
    ``spread`` on every continuous unknown (clipped to the space), same placement."""
    base = around.take(np.repeat(np.arange(len(around.radius)), per))
    V, n = base.mass_error.shape

    def step(x, shape):
        return x * np.exp(spread * rng.standard_normal(shape))

    return Variants(
        radius=space.radius.clip(step(base.radius, V)),
        mass_error=space.mass_error.clip(step(base.mass_error, (V, n))),
        com_error=space.com_error.clip(step(base.com_error, (V, n))),
        inertia_error=space.inertia_error.clip(step(base.inertia_error, (V, n))),
        co_margin=space.co_margin.clip(step(base.co_margin, V)),
        placement=base.placement,
        scale=np.where(base.placement == PLACEMENTS.index("output"), space.output_scale.clip(step(base.scale, V)),
                       space.scale.clip(step(base.scale, V))),
    )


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
