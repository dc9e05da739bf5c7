"""The calibration's config: Hydra structured configs, defaults from :class:`Space` and
:class:`Settings` (each default in one place: the Python dataclasses)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional

from hydra.core.config_store import ConfigStore

from ...calibrate.families import FAMILIES, RELAXATIONS
from ...calibrate.run import Settings
from ...calibrate.space import Range, Space

__all__ = ["CalibrationConfig", "SCHEMA"]

SCHEMA = "jilc_calibrate_schema"  # the ConfigStore name conf/calibrate.yaml lists first


@dataclass
class RangeConf:
    low: float
    high: float
    log: bool = False


def _range(name: str):
    r: Range = getattr(Space, name)
    return field(default_factory=lambda: RangeConf(r.low, r.high, r.log))


@dataclass
class SpaceConf:
    """Ranges of the unknowns (docs/model.md#2-assumptions-where-the-paper-is-silent)."""

    radius: RangeConf = _range("radius")  # [m] link radius of the true robot
    mass_error: RangeConf = _range("mass_error")  # estimate's mass factor per link
    com_error: RangeConf = _range("com_error")  # estimate's COM factor per link
    inertia_error: RangeConf = _range("inertia_error")  # estimate's inertia factor per link
    co_margin: RangeConf = _range("co_margin")  # [rad] Q_max = max_t |q_d| + margin
    placements: List[str] = field(default_factory=lambda: list(Space.placements))
    scale: RangeConf = _range("scale")  # disturbance scale (torque, acceleration)
    output_scale: RangeConf = _range("output_scale")  # disturbance scale as an output offset
    target_rho: Optional[float] = Space.target_rho  # estimates scaled to this rho (null: as drawn)


_S = {f.name: f.default for f in dataclasses.fields(Settings)}


@dataclass
class CalibrationConf:
    space: SpaceConf = field(default_factory=SpaceConf)
    samples: int = _S["samples"]  # variants of the broad first stage
    refine_best: int = _S["refine_best"]  # the second stage samples around this many best
    refine_per: int = _S["refine_per"]  # ... this many variants each
    refine_spread: float = _S["refine_spread"]  # relative step size of the second stage
    batch_variants: int = _S["batch_variants"]  # variants per engine call (x 6 runs)
    seed: int = _S["seed"]
    dt: float = _S["dt"]
    fine_dt: float = _S["fine_dt"]  # the best variant is re-run at this step (0: not)
    fine_batch_variants: int = _S["fine_batch_variants"]  # variants per engine call at fine_dt (0: all in one)
    schedule: Optional[str] = _S["schedule"]  # each engine call's schedule: lockstep, queue (null: the planner's)
    eps: float = _S["eps"]
    mu: float = _S["mu"]
    max_iterations: int = _S["max_iterations"]
    penalty: float = _S["penalty"]  # score = distance + penalty x failed claims


@dataclass
class LadderConf:
    """The parsimony ladder (jilc.calibrate.families; docs/calibration.md)."""

    enabled: bool = False  # climb the ladder instead of one search
    families: List[str] = field(default_factory=lambda: [f.name for f in FAMILIES + RELAXATIONS])
    rerank: int = 8  # the screen's best of each continuous family re-run at fine_dt
    rerank_discrete: int = 64  # every variant of a discrete family, up to this many, re-run at fine_dt
    screen: Optional[str] = None  # a recorded calibration_screen.json to re-rank (null: screen afresh)
    screen_summary: Optional[str] = None  # the ladder file that recorded it (its provenance, screen time)
    done_seconds: Optional[float] = None  # resume=true: the fine seconds of finished calls whose file lacks them
    samples_per_free: int = 32  # a family's first stage draws min(samples, this x its free unknowns)
    claim7_at_fine: str = "decisive"  # claim 7 at fine_dt: "all" families' bests (one call), "decisive" where it can decide the goal
    figure_family: Optional[str] = None  # the family of both figures (null: counts the last non-relaxed, pairs pairs_family)


@dataclass
class CalibrationConfig:
    calibration: CalibrationConf = field(default_factory=CalibrationConf)
    ladder: LadderConf = field(default_factory=LadderConf)
    top: int = 10  # rows of the best-variants table
    figures: bool = True
    progress: bool = True
    resume: bool = False  # continue from calibration_state.npz; skip a finished calibration


ConfigStore.instance().store(name=SCHEMA, node=CalibrationConfig)
