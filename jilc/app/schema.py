"""The config's types and defaults: Hydra structured configs, registered in the ConfigStore.

Every default of the config is set here, once, and taken from the Python object that
holds it: the gain sets from :data:`jilc.engine.gains.PAPER_GAINS`, the paper's
masses and gravity from :mod:`jilc.model.robot`, the unknowns of the model (link
radius, the estimate's errors, the CO margin, the disturbance's placement and scale)
from the calibrated variant :data:`jilc.model.calibrated.CALIBRATED`, the sines and
waypoints of ``reference`` and ``disturbance`` from :mod:`jilc.model.references` ((3.3)
and eta_3 of (3.7) written in their forms), the simulation and ILC settings from the defaults of :func:`jilc.run_ilc`; the app's own defaults (output,
grid, gain scales, algorithms) are set here too. Why Python and not yaml: these numbers are facts of the Python API, which notebooks
use without Hydra; stating them again in conf/ would let the two drift apart. So the
yaml files of conf/ hold no default, only comments and the values of the options that
differ from it (``estimate=exact``, ``disturbance=off``, ``grid=kp_lp``);
``python -m jilc --cfg job`` prints the composed config.

The types are checked by Hydra when it composes a config, and by
:func:`typed_config` for a plain dict (a notebook's).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..engine import distributed
from ..engine.gains import GAIN_FIELDS, PAPER_GAINS
from ..engine.loop import run_ilc
from ..model.calibrated import CALIBRATED
from ..model.references import PAPER_ETA3_SINES, PAPER_SINES, PAPER_WAYPOINTS
from ..model.robot import PAPER_MASSES, paper_robot
from .errors import ConfigError

__all__ = ["Config", "SCHEMA", "typed_config"]

SCHEMA = "jilc_schema"  # the ConfigStore name conf/config.yaml lists first in its defaults


def _defaults(fn) -> dict:
    """The keyword defaults of ``fn``'s signature."""
    return {k: p.default for k, p in inspect.signature(fn).parameters.items() if p.default is not p.empty}


_RUN, _ROBOT = _defaults(run_ilc), _defaults(paper_robot)
# The model's unknowns default to the calibrated variant (jilc.model.calibrated); the
# Python functions' own defaults are the first guess (+experiment=first_guess).
_CAL = CALIBRATED


def _list(values):
    return field(default_factory=lambda: list(values))


def _value(value):
    """A default that may be a nested tuple (lists in the config)."""
    plain = (lambda v: [plain(x) for x in v] if isinstance(v, tuple) else v)
    return field(default_factory=lambda: plain(value))


@dataclass
class RobotConf:
    """The true arm, :func:`jilc.paper_robot` (paper Table 1, homogeneous cylinders)."""

    radius: Any = _CAL["radius"]  # [m] link radius (calibrated assumption), a number or a list of n
    masses: List[float] = _list(PAPER_MASSES)  # [kg] Table 1
    gravity: List[float] = _list(_ROBOT["gravity"])  # [m/s^2]
    viscous: Any = _ROBOT["viscous"]  # [N m s/rad], a number or a list of n
    coulomb: Any = _ROBOT["coulomb"]  # [N m], a number or a list of n
    # robot=urdf (docs/model.md#10-references-and-disturbances-from-config): a revolute serial chain
    # of a URDF file (robot.path) or of example-robot-data (robot.name, e.g. ur5), from the link
    # robot.base (null: the root) to the link robot.tip (null: the one leaf); radius and masses unused.
    kind: str = "paper"  # paper or urdf
    name: Optional[str] = None  # an example-robot-data robot (jilc.model.urdf.example_robot_urdf)
    path: Optional[str] = None  # a URDF file; replaces robot.name when given
    base: Optional[str] = None
    tip: Optional[str] = None


@dataclass
class EstimateConf:
    """The estimate Ahat: the robot's geometry with per-link errors (:func:`jilc.paper_estimate`).

    docs/model.md#7-the-estimate-and-the-convergence-factor-rho
    """

    radius: Any = _CAL["radius"]  # a number or a list of n
    mass_scale: Any = _list(_CAL["mass_scale"])  # a number (every link) or a list of n
    com_scale: Any = _list(_CAL["com_scale"])  # the COM (from joint i) x this, a number or a list of n
    inertia_scale: Any = _list(_CAL["inertia_scale"])  # the inertia x this; null: scaled with the mass
    # The errors above raised to the power that gives this rho (jilc.model.variants.scale_to_rho);
    # null: as given.
    target_rho: Optional[float] = None
    # Explicit per-link parameters (conf/estimate/identified.yaml): masses (n), coms (n x 3, from
    # joint i), inertias (n x 3 x 3, about the COM), in link i's frame; they replace the scales above.
    masses: Any = None
    coms: Any = None
    inertias: Any = None


@dataclass
class GainSetConf:
    """One gain set; each matrix a diagonal (list of n) or an n x n list; None = set1's."""

    Kp: Any = None
    Kv: Any = None
    Lp: Any = None
    Lv: Any = None


def _paper_sets() -> dict:
    return {name: GainSetConf(**{f: list(g[f]) for f in GAIN_FIELDS}) for name, g in PAPER_GAINS.items()}


@dataclass
class GainsConf:
    sets: Dict[str, GainSetConf] = field(default_factory=_paper_sets)  # (3.8), (3.11), (3.12)
    custom: GainSetConf = field(default_factory=GainSetConf)  # run as gain set `custom` when any is set
    feedback_scale: float = 1.0  # multiplies Kp, Kv of every set
    learning_scale: float = 1.0  # multiplies Lp, Lv of every set


@dataclass
class ReferenceConf:
    """The desired trajectory q_d (docs/model.md#10-references-and-disturbances-from-config)."""

    kind: str = "paper"  # paper ((3.3)), sines or waypoints
    # sines: q_d,i = offsets_i + sum_m amplitudes_im sin(frequencies_im t + phases_im); amplitudes
    # n lists of m (or a list of n, m = 1); frequencies [rad/s] and phases [rad] a number or that
    # shape; offsets a number or a list of n. Default: (3.3) as sines.
    amplitudes: Any = _value(PAPER_SINES["amplitudes"])
    frequencies: Any = _value(PAPER_SINES["frequencies"])
    phases: Any = _value(PAPER_SINES["phases"])
    offsets: Any = _value(PAPER_SINES["offsets"])
    # waypoints: the minimum-jerk spline through positions (k lists of n) at times (k, from 0,
    # strictly increasing, the last <= sim.T), or through the rows t, q1..qn of the CSV file
    # reference.csv (replaces times and positions). Default: (3.3) at t = 0, pi/2, .., 2 pi.
    times: Any = _value(PAPER_WAYPOINTS["times"])
    positions: Any = _value(PAPER_WAYPOINTS["positions"])
    csv: Optional[str] = None


@dataclass
class DisturbanceConf:
    scale: float = _CAL["disturbance_scale"]  # factor on eta of (3.7)
    placement: str = _CAL["disturbance_placement"]  # torque, acceleration (A(q) eta) or output (y = q + eta)
    kind: str = "paper"  # paper (eta of (3.7)) or sines (the keys below); disturbance=off: scale 0
    # sines: eta_i = offsets_i + sum_m amplitudes_im sin(frequencies_im t + phases_im), shapes as
    # reference.amplitudes (a number: the same on every joint). Default: eta_3 of (3.7),
    # 0.5 (1 - cos 2t), on every joint.
    amplitudes: Any = PAPER_ETA3_SINES["amplitudes"]
    frequencies: Any = PAPER_ETA3_SINES["frequencies"]  # [rad/s]
    phases: Any = PAPER_ETA3_SINES["phases"]  # [rad]
    offsets: Any = PAPER_ETA3_SINES["offsets"]


@dataclass
class SimConf:
    dt: float = _RUN["dt"]  # sample step; N = round(T / dt)
    substeps: int = _RUN["substeps"]  # RK4 steps per sample
    T: float = _RUN["T"]  # trial duration (3.3)
    dtype: str = _RUN["dtype"]  # float64 or float32


@dataclass
class IlcConf:
    eps: float = _RUN["eps"]  # BEA radius
    mu: float = _RUN["mu"]  # accuracy goal (3.6)
    max_iterations: int = _RUN["max_iterations"]
    # {q_min: [...], q_max: [...]}; None: the default CO box
    # (docs/model.md#2-assumptions-where-the-paper-is-silent). Typed Any, not a dataclass:
    # OmegaConf 2.3 cannot merge a dict into an Optional dataclass that is None.
    bounds: Any = _RUN["bounds"]
    co_margin: Optional[float] = _CAL["co_margin"]  # the default box's margin over max_t |q_d|; null: eps
    # The default CO box (ilc.bounds null): limits = the robot's joint limits when its URDF gives
    # them for every joint of the chain (else as reference); reference = max_t |q_d,i| + co_margin.
    co_box: str = "limits"
    divergence_guard: float = _RUN["divergence_guard"]


@dataclass
class LawConf:
    """The learning laws (docs/laws.md)."""

    kinds: List[Any] = _list([_RUN["law"]])  # crossed with gain_sets x algorithms: model_based (3.2), pd,
    # gradient, norm_optimal, or a registered law's name; or a dict {kind, label, and any of gamma_p,
    # gamma_d, q_cutoff, beta, weight_q, weight_r}: those keys for its runs (labelled set/label)
    # the pd law's gains on e and e': a number (times I), n numbers (the diagonal) or n x n; null: zeros
    gamma_p: Any = _RUN["gamma_p"]
    gamma_d: Any = _RUN["gamma_d"]
    q_cutoff: Optional[float] = _RUN["q_cutoff"]  # the Q filter's cutoff [Hz] on every run; null: no filter
    q_order: int = _RUN["q_order"]  # the Q filter's Butterworth order, 1 or 2
    beta: float = _RUN["beta"]  # the gradient law's step size: u_k + beta J^T e, >= 0
    weight_q: float = _RUN["weight_q"]  # the norm-optimal law's weight on ||e_{k+1}||^2, > 0
    weight_r: float = _RUN["weight_r"]  # the norm-optimal law's weight on ||u_{k+1} - u_k||^2, > 0
    cg_tol: float = _RUN["cg_tol"]  # the norm-optimal law's conjugate-gradient relative residual, > 0
    cg_maxiter: int = _RUN["cg_maxiter"]  # the norm-optimal law's most conjugate-gradient steps


@dataclass
class ArmConf:
    """The real arm (docs/robust.md): actuator limits, the sensor, trial-varying disturbances,
    the seed. Every default is the paper's ideal arm (nothing of it compiled)."""

    # [N m] |u + u_fb| per joint: a number, n numbers, null (none) or `urdf` (robot=urdf: the
    # URDF's <limit effort>)
    torque_limit: Any = _RUN["torque_limit"]
    # [N m / s] |d tau / dt| per joint on the applied torque (each sample's within r dt of the
    # last one's): a number, n numbers or null (none)
    torque_rate_limit: Any = _RUN["torque_rate_limit"]
    sensor: str = _RUN["sensor"]  # exact (the state) or encoder (positions + noise, quantised)
    sensor_sigma: Any = _RUN["sensor_sigma"]  # [rad] the encoder's noise std, a number or n
    sensor_quantum: Any = _RUN["sensor_quantum"]  # [rad] the encoder's resolution (0: none)
    derivative: str = _RUN["derivative"]  # the update's q', q'' from encoder samples: central, savgol, lowpass
    savgol_window: int = _RUN["savgol_window"]  # [samples], odd
    savgol_order: int = _RUN["savgol_order"]  # >= 2
    derivative_cutoff: Optional[float] = _RUN["derivative_cutoff"]  # [Hz] the lowpass derivative's
    seed: Any = _RUN["seed"]  # an integer: every run's draws (the same for every run of the batch)
    eta_amplitude_sigma: Any = _RUN["eta_amplitude_sigma"]  # relative std of eta's amplitude per trial
    noise_torque_sigma: Any = _RUN["noise_torque_sigma"]  # [N m] the band-limited noise torque's std
    noise_torque_cutoff: Optional[float] = _RUN["noise_torque_cutoff"]  # [Hz] the noise torque's band
    initial_error_sigma: Any = _RUN["initial_error_sigma"]  # [rad] std of q_k(0) - q_d(0), a number or n
    # [s] a digital controller's period, a multiple of sim.dt; null: the paper's continuous feedback
    control_period: Optional[float] = _RUN["control_period"]
    input_delay: Any = _RUN["input_delay"]  # [control samples] the digital controller's input delay
    velocity_cutoff: Optional[float] = _RUN["velocity_cutoff"]  # [Hz] its encoder velocity's low-pass; null: none
    # Axes crossed with the runs (gain sets x algorithms x laws): name -> list of values; a
    # value is a dict of the keys above (with an optional `label`) or, for an axis named
    # after one of them, its value. Each run's label gains `name=label` per axis.
    cross: Dict[str, Any] = field(default_factory=dict)


@dataclass
class OutputConf:
    figures: bool = True  # write the PNG figures
    progress: bool = True  # progress bar over the iterations
    trajectory_every: int = 20  # keep every trial's positions every this many samples (Fig. 4); 0 = last only
    rho: bool = True  # compute rho of (2.4)
    certify: bool = False  # each run's convergence certificate (jilc.certify) in summary.json's "certificates"
    certify_iterations: int = 200  # the certificates' Lanczos / power-iteration steps (sigma: a lower bound)
    checkpoint_every: int = 1  # save checkpoint.npz every this many iterations; 0 = never
    checkpoint_interval: float = 60.0  # [s] at least this long between two saves (1 process); 0 = every due one
    final_signals: Optional[bool] = None  # write each run's last u and q; null: for batches of at most 64 runs


@dataclass
class AxisConf:
    name: str = MISSING  # Kp, Kv, Lp or Lv
    start: float = MISSING
    stop: float = MISSING
    num: int = MISSING


@dataclass
class GridConf:
    enabled: bool = False  # an in-process grid of gains instead of gain_sets
    base: str = "set1"  # the gain set whose x and y gains the grid replaces
    x: Optional[AxisConf] = None
    y: Optional[AxisConf] = None


@dataclass
class DistributedConf:
    """Multi-process JAX (:mod:`jilc.engine.distributed`): one batch over every process's devices."""

    enabled: bool = False  # join the processes of a multi-process run (distributed=cluster)
    coordinator: Optional[str] = None  # HOST:PORT that process 0 serves; null: from the cluster's environment
    num_processes: Optional[int] = None  # null: from the cluster's environment (SLURM, Open MPI, ...)
    process_id: Optional[int] = None  # 0..num_processes-1; null: from the cluster's environment
    timeout: int = distributed.DEFAULT_TIMEOUT  # [s] for every process to connect, else each exits
    peer_timeout: int = distributed.DEFAULT_PEER_TIMEOUT  # [s] without a heartbeat before the others exit


@dataclass
class Config:
    """The whole config of one job."""

    robot: RobotConf = field(default_factory=RobotConf)
    estimate: EstimateConf = field(default_factory=EstimateConf)
    gains: GainsConf = field(default_factory=GainsConf)
    gain_sets: List[str] = _list(PAPER_GAINS)  # names under gains.sets, or `custom`
    algorithms: List[str] = _list(["bea", "co"])  # the paper's two; `ilc` is the unconstrained baseline
    reference: ReferenceConf = field(default_factory=ReferenceConf)
    disturbance: DisturbanceConf = field(default_factory=DisturbanceConf)
    sim: SimConf = field(default_factory=SimConf)
    ilc: IlcConf = field(default_factory=IlcConf)
    law: LawConf = field(default_factory=LawConf)
    arm: ArmConf = field(default_factory=ArmConf)
    output: OutputConf = field(default_factory=OutputConf)
    grid: GridConf = field(default_factory=GridConf)
    distributed: DistributedConf = field(default_factory=DistributedConf)
    resume: bool = False  # continue from checkpoint.npz; skip a job whose results are complete


ConfigStore.instance().store(name=SCHEMA, node=Config)


def typed_config(cfg: dict) -> dict:
    """``cfg`` (a plain dict) checked against :class:`Config` and completed with its defaults.

    Raises :class:`ConfigError` naming the key of a value of the wrong type.
    """
    try:
        merged = OmegaConf.merge(OmegaConf.structured(Config), {k: v for k, v in cfg.items() if k != "hydra"})
        return OmegaConf.to_container(merged, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as err:
        raise ConfigError(f"{err.full_key or 'config'}: {err.msg.splitlines()[0]}") from None
