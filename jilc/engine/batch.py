"""A validated batch: the checks of every run_ilc argument, and the arrays the trial reads.

:func:`prepare` is the one place where the arguments of :func:`jilc.run_ilc` are
checked. Every error is a one-line ``ValueError`` whose message starts with the
argument's name (``eps: must be ...``); the app maps those names to config keys.
What fixes shapes and code is a Python value in :class:`Static` (hashed into the
jit cache key); what may differ per run is an array leaf of :class:`Params`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.paper_signals import desired as paper_desired
from ..model.paper_signals import disturbance as paper_disturbance
from ..model import closed_form
from ..model.robot import FIELD_NDIM, Robot, robot_batch_size, validate_robot
from .components.feedback import ComputedTorque, FeedbackParams
from .components import q_filter
from .components.laws import (LAWS, GradientLaw, GradientParams, LawParams, ModelBasedLaw, ModelBasedParams,
                              NormOptimalLaw, NormOptimalParams, PDLaw, PDParams)
from .components.plant import ACCELERATION, OUTPUT, PLACEMENTS, TORQUE, DisturbanceParams, Frozen, Plant, PlantParams
from .components.plant import PLANTS
from .components.registry import kinds_and_codes
from .components.sensor import ExactSensor
from .components import actuator as actuator_
from .components import randomness
from .components.sensor import DERIVATIVES, Encoder, SensorParams
from .components.variation import Repeating, VariationParams, Varying
from .components.timing import Continuous, Digital, TimingParams
from .components.stop_rules import STOP_RULES, StopParams
from .gains import GAIN_FIELDS, Gains, gain_matrices
from .thresholds import CHUNK, SMALL_BATCH, SMALL_CHUNK

__all__ = ["ALGORITHMS", "DTYPES", "ILC", "BEA", "CO", "PLACEMENTS", "TORQUE", "ACCELERATION", "OUTPUT", "CHUNK", "SMALL_BATCH", "SMALL_CHUNK",
           "Params", "Static", "Batch", "prepare", "default_bounds", "pad_samples", "check_positive_int"]

ALGORITHMS = ("ilc", "bea", "co")  # the built-in stop rules (components/stop_rules.py); more can be registered
ILC, BEA, CO = 0, 1, 2  # their indices in ALGORITHMS
DTYPES = ("float64", "float32")


def check_positive_int(value, name: str) -> int:
    """``value`` as an int >= 1, else a one-line ValueError naming ``name``."""
    if isinstance(value, bool) or not (isinstance(value, (int, np.integer)) and value >= 1):
        raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
    return int(value)


@functools.partial(jax.jit, static_argnums=0)
def _positions(reference: Callable, t):
    """q_d of ``reference`` at times ``t``, as one compiled program (op by op, each jnp
    call of the paper's reference was a program of its own: 0.9 s at every prepare)."""
    return reference(t)[0]


def default_bounds(eps=0.3, T: float = 2.0 * math.pi, num: int = 100_001,
                   reference: Callable = paper_desired):
    """The default CO box (docs/model.md#2-assumptions-where-the-paper-is-silent):
    Q_max_i = max_t |q_d,i(t)| + eps, Q_min = -Q_max.

    Args:
      eps: the margin over the reference's peak [rad], a scalar (boxes of shape (n,))
        or an array (B,) (boxes (B, n)).
      T: the trial length [s].
      num: the maximum is taken over this many points of [0, T].
      reference: a function of time returning (q_d, q'_d, q''_d); default (3.3).

    Returns:
      (Q_min, Q_max).
    """
    t = np.linspace(0.0, T, num)
    peak = np.max(np.abs(np.asarray(_positions(reference, t), dtype=np.float64)), axis=0)
    q_max = peak + np.asarray(eps, dtype=np.float64)[..., None]
    return -q_max, q_max


class Params(NamedTuple):
    """Per-run parameters, batch axis last: each component's, and the run's goal and guard."""

    plant: PlantParams  # the true robot's per-run fields, the disturbance's scale and placement
    estimate: dict  # per-run fields of the estimate (model variants), batch axis last
    feedback: FeedbackParams  # Kp, Kv of (3.1)
    stop: StopParams  # the run's stop rule, eps, the CO box
    law: LawParams  # the run's learning law, its gains, the Q filter's coefficients
    mu: jnp.ndarray  # (B,) accuracy goal
    guard: jnp.ndarray  # (B,) divergence guard on |q|, |q'|
    # --- the real arm (docs/robust.md); None where the batch has none of it ---
    actuator: actuator_.ActuatorParams | None = None  # torque limits
    sensor: SensorParams | None = None  # the encoder's sigma, quantum, derivative filter
    variation: VariationParams | None = None  # the trial-varying disturbances
    timing: object = None  # a digital controller's TimingParams (components/timing.py)
    key: jnp.ndarray | None = None  # (2, B) uint32: each run's key (randomness.keys of its seed)


@dataclasses.dataclass(frozen=True)
class Static:
    """What fixes shapes and code: Python values and component kinds, hashed into the
    jit cache key."""

    n: int
    N: int
    dt_eff: float
    substeps: int
    tie: bool  # multi-output fusion of each stage (la.tie); False only to measure its effect
    dtype: str  # "float64" (default) or "float32": the on-device state, signals and u
    chunk: int  # samples per chunk of the trial's scan (a trial stops at the first chunk with no run alive)
    reference: Callable  # t -> (q_d, q'_d, q''_d) (3.3)
    disturbance: Callable  # t -> eta (3.7)
    plant: Plant  # the true robot's shared fields, the disturbance placements present
    estimate: Frozen  # the estimate's shared fields (the controller's model)
    shared_kinematics: bool  # robot and estimate share joint axes, links and COMs in every run
    sensor: ExactSensor
    feedback: ComputedTorque
    stop_rules: tuple  # the stop rule kinds present in the batch (Params.stop.rule indexes them)
    laws: tuple  # the learning law kinds present in the batch (Params.law.law indexes them)
    q_order: int = 0  # the Q filter's Butterworth order; 0: no run of the batch filters
    actuator: object = actuator_.Ideal()  # the actuator (components/actuator.py)
    variation: Repeating = Repeating()  # the trial-varying disturbances (components/variation.py)
    timing: object = Continuous()  # the feedback's timing (components/timing.py)

    @property
    def draws(self) -> bool:
        """A trial of the batch draws random numbers (components/randomness.py)."""
        return self.sensor.noisy or self.variation.any

    @property
    def samples(self) -> int:
        """Length of the on-device sample axis: N + 1 rounded up to whole chunks."""
        return -(-(self.N + 1) // self.chunk) * self.chunk


def pad_samples(st: Static, arrays) -> tuple:
    """Each (N+1, ...) host array of ``arrays`` as the device layout: zero samples
    appended up to (st.samples, ...), in the batch's dtype."""
    return tuple(jnp.asarray(np.pad(np.asarray(a), [(0, st.samples - np.shape(a)[0])] + [(0, 0)] * (np.ndim(a) - 1)),
                             st.dtype) for a in arrays)




def _per_run(value, B: int, name: str, shape=()) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape == shape:
        return np.broadcast_to(a, (B,) + shape).copy()
    if a.shape == (B,) + shape:
        return a
    raise ValueError(f"{name}: expected shape {shape} or {(B,) + shape}, got {a.shape}")


def _batch_size(*sizes) -> int:
    sizes = {s for s in sizes if s != 1}
    if len(sizes) > 1:
        raise ValueError(f"batch sizes do not match: {sorted(sizes)} (batched arguments need one length B)")
    return sizes.pop() if sizes else 1


def _leading(value, unbatched_ndim: int) -> int:
    a = np.asarray(value)
    return a.shape[0] if a.ndim > unbatched_ndim else 1


def _same_kinematics(robot: Robot, estimate: Robot, B: int) -> bool:
    """Robot and estimate share joint axes, links and COMs in every run."""
    def full(x, f):
        return np.broadcast_to(np.asarray(getattr(x, f)), (B,) + np.shape(getattr(x, f))[-FIELD_NDIM[f]:])
    return all(np.array_equal(full(robot, f), full(estimate, f)) for f in ("axes", "links", "coms"))


def _split_model(robot: Robot, B: int) -> tuple:
    """(Robot of the fields every run shares, dict of the per-run fields, batch axis last).

    Shared fields fold into the compiled code (structural zeros vanish); a field that
    differs between runs is an array leaf, so thousands of model variants run in one
    compiled call. The joint axes fix the code's structure and must be shared.
    """
    fixed, leaves = {}, {}
    for f, d in FIELD_NDIM.items():
        a = np.asarray(getattr(robot, f), dtype=np.float64)
        if a.ndim == d + 1 and np.all(a == a[:1]):
            a = a[0]
        if a.ndim == d:
            fixed[f] = a
        elif f == "axes":
            raise ValueError("robot.axes: the joint axes must be the same in every run of a batch")
        else:
            fixed[f] = None
            leaves[f] = np.moveaxis(np.broadcast_to(a, (B,) + a.shape[1:]), 0, -1)
    return Robot(**fixed), leaves


def _nested(m: np.ndarray, dtype="float64") -> tuple:
    """(B, n, n) -> n x n nested tuple of (B,) arrays."""
    return tuple(tuple(jnp.asarray(m[:, i, j], dtype) for j in range(m.shape[2])) for i in range(m.shape[1]))


@dataclasses.dataclass(frozen=True)
class Batch:
    """A validated batch, ready for the jitted iteration: static part and array leaves."""

    st: Static
    p: Params
    algorithms: tuple
    gains: Gains  # (B, n, n) each
    eps: np.ndarray
    mu: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    disturbance_scale: np.ndarray
    placements: tuple = ()  # (B,) str, where each run's disturbance enters
    laws: tuple = ()  # (B,) str, each run's learning law


def prepare(
    robot: Robot,
    estimate: Robot,
    gains: Gains,
    algorithm,
    *,
    dt: float = 1e-3,
    substeps: int = 1,
    eps=0.3,
    mu=0.005,
    bounds=None,
    disturbance_scale=1.0,
    T: float = 2.0 * math.pi,
    divergence_guard=1e4,
    reference: Callable = paper_desired,
    disturbance: Callable = paper_disturbance,
    disturbance_placement="torque",
    co_margin=None,
    dtype: str = "float64",
    law="model_based",
    gamma_p=None,
    gamma_d=None,
    q_cutoff=None,
    q_order: int = 2,
    beta=1.0,
    weight_q=1.0,
    weight_r=1e-6,
    cg_tol: float = 1e-10,
    cg_maxiter: int = 200,
    law_params=None,
    torque_limit=None,
    torque_rate_limit=None,
    sensor: str = "exact",
    sensor_sigma=0.0,
    sensor_quantum=0.0,
    derivative: str = "savgol",
    savgol_window: int = 21,
    savgol_order: int = 3,
    derivative_cutoff=None,
    seed=0,
    eta_amplitude_sigma=0.0,
    noise_torque_sigma=0.0,
    noise_torque_cutoff=None,
    initial_error_sigma=0.0,
    control_period=None,
    input_delay=0,
    velocity_cutoff=None,
    plant=None,
) -> Batch:
    """Validate the arguments of :func:`run_ilc` and build the batch (see there)."""
    n, algos = _check_model(robot, estimate, algorithm, dtype)
    substeps = check_positive_int(substeps, "substeps")
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"T: must be finite and > 0, got {float(T)!r}")
    if not (np.isfinite(dt) and 0 < dt <= T):
        raise ValueError(f"dt: must be in (0, T={T:g}], got {float(dt)!r}")

    mats = gain_matrices(gains, n)
    places = [disturbance_placement] if isinstance(disturbance_placement, str) else list(disturbance_placement)
    for name in places:
        if name not in PLACEMENTS:
            raise ValueError(f"disturbance_placement: unknown name {name!r}; expected one of {list(PLACEMENTS)}")
    B = _batch_size(
        *(m.shape[0] for m in mats), len(algos), len(places), robot_batch_size(robot), robot_batch_size(estimate),
        _leading(eps, 0), _leading(mu, 0), _leading(disturbance_scale, 0),
        *([] if co_margin is None else [_leading(co_margin, 0)]),
        *([] if bounds is None else [_leading(bounds[0], 1), _leading(bounds[1], 1)]),
        *_law_sizes(law, gamma_p, gamma_d, q_cutoff),
        _leading(beta, 0), _leading(weight_q, 0), _leading(weight_r, 0),
        *(_leading(x, 1) for x in (torque_limit, torque_rate_limit, sensor_sigma, sensor_quantum, noise_torque_sigma,
                                    initial_error_sigma) if x is not None),
        *(_leading(x, 0) for x in (seed, eta_amplitude_sigma, derivative_cutoff, noise_torque_cutoff,
                                    input_delay, velocity_cutoff) if x is not None),
    )
    mats = [np.broadcast_to(m, (B, n, n)).copy() for m in mats]
    algos = algos * B if len(algos) == 1 else algos
    places = places * B if len(places) == 1 else places
    robot_fixed, robot_leaves = _split_model(robot, B)
    estimate_fixed, estimate_leaves = _split_model(estimate, B)
    eps_b, mu_b, scale_b, guard_b = _per_run_values(B, eps, mu, disturbance_scale, divergence_guard)
    for field, m in zip(GAIN_FIELDS, mats):
        bad = ~np.isfinite(m) | (m < 0)
        if bad.any():
            raise ValueError(f"gains.{field}: entries must be finite and >= 0, got {float(m[bad][0])!r}")
    if bounds is None:  # one evaluation of the reference for the whole batch
        q_min, q_max = default_bounds(_co_margin(co_margin, eps_b, B), T, reference=reference)
    elif co_margin is not None:
        raise ValueError("co_margin: give the CO box as bounds or as co_margin, not both")
    else:
        q_min, q_max = _check_bounds(bounds, B, n, algos, reference)

    N = int(round(T / dt))
    rules, rule_codes, algos = kinds_and_codes(STOP_RULES, algos)
    diagonal = all(np.array_equal(m, m * np.eye(n)) for m in mats)
    laws, law_p, law_names, q_order = _law_part(law, gamma_p, gamma_d, q_cutoff, q_order, B, n, T / N, N,
                                                ModelBasedParams(Lp=_nested(mats[2], dtype), Lv=_nested(mats[3], dtype)),
                                                diagonal, dtype)
    laws, law_p = _trial_level_part(laws, law_p, B, n, beta, weight_q, weight_r, cg_tol, cg_maxiter, law_params,
                                    dtype)
    real = _real_arm(B, n, N, T / N, dtype, (torque_limit, torque_rate_limit), sensor, sensor_sigma, sensor_quantum, derivative,
                     savgol_window, savgol_order, derivative_cutoff, seed, eta_amplitude_sigma, noise_torque_sigma,
                     noise_torque_cutoff, initial_error_sigma)
    _timing_part(real, B, N, T / N, T, dtype, control_period, input_delay, velocity_cutoff)
    _trial_level_arm(laws, real, torque_limit)
    plant_kind = Plant(robot=Frozen(robot_fixed), placements=tuple(sorted({PLACEMENTS.index(x) for x in places})),
                       closed_form=closed_form.mismatch(robot) is None
                       and closed_form.mismatch(estimate, "estimate") is None)
    if plant is not None:  # a plant kind of its own (components/plant.py: PLANTS; e.g. MJX)
        plant_kind = PLANTS.resolve(plant).bind(plant_kind, closed_form.mismatch(estimate, "estimate") is None, n)
    st = Static(
        n=n, N=N, dt_eff=T / N, substeps=substeps, tie=True, dtype=dtype,
        chunk=min(SMALL_CHUNK if B <= SMALL_BATCH else CHUNK, N + 1),
        reference=reference, disturbance=disturbance,
        plant=plant_kind,
        estimate=Frozen(estimate_fixed), shared_kinematics=_same_kinematics(robot, estimate, B),
        sensor=real["sensor"], feedback=ComputedTorque(diagonal=diagonal), stop_rules=rules,
        laws=laws, q_order=q_order, actuator=real["actuator"], variation=real["variation"],
        timing=real["timing"],
    )
    f = lambda x: jnp.asarray(x, dtype)
    p = Params(
        plant=PlantParams(robot={k: f(v) for k, v in robot_leaves.items()},
                          disturbance=DisturbanceParams(
                              scale=f(scale_b), placement=jnp.asarray([PLACEMENTS.index(x) for x in places], jnp.int32))),
        estimate={k: f(v) for k, v in estimate_leaves.items()},
        feedback=FeedbackParams(Kp=_nested(mats[0], dtype), Kv=_nested(mats[1], dtype)),
        stop=StopParams(rule=jnp.asarray(rule_codes, jnp.int32), eps=f(eps_b),
                        q_min=tuple(f(q_min[:, i]) for i in range(n)), q_max=tuple(f(q_max[:, i]) for i in range(n))),
        law=law_p,
        mu=f(mu_b), guard=f(guard_b), **real["params"],
    )
    return Batch(st=st, p=p, algorithms=tuple(algos), gains=Gains(*mats), eps=eps_b, mu=mu_b,
                 q_min=q_min, q_max=q_max, disturbance_scale=scale_b, placements=tuple(places), laws=law_names)


def _check_model(robot: Robot, estimate: Robot, algorithm, dtype: str):
    """The robot, the estimate, the algorithm names and the dtype; returns (n, algorithms)."""
    if dtype not in DTYPES:
        raise ValueError(f"dtype: must be one of {list(DTYPES)}, got {dtype!r}")
    validate_robot(robot, "robot")
    validate_robot(estimate, "estimate")
    n = robot.n
    if estimate.n != n:
        raise ValueError(f"estimate: has {estimate.n} joints, robot has {n}")
    algos = [algorithm] if isinstance(algorithm, (str,)) or hasattr(algorithm, "check") else list(algorithm)
    if not algos:
        raise ValueError(f"algorithm: name at least one of {list(STOP_RULES.names())}")
    for a in algos:
        STOP_RULES.resolve(a)
    return n, algos


def _per_run_values(B: int, eps, mu, disturbance_scale, divergence_guard) -> tuple:
    """eps, mu, the disturbance scale and the guard as (B,) arrays, each checked."""
    eps_b = _per_run(eps, B, "eps")
    mu_b = _per_run(mu, B, "mu")
    scale_b = _per_run(disturbance_scale, B, "disturbance_scale")
    guard_b = _per_run(divergence_guard, B, "divergence_guard")
    for name, values in (("eps", eps_b), ("mu", mu_b), ("divergence_guard", guard_b)):
        bad = ~(np.isfinite(values) & (values > 0))
        if bad.any():
            raise ValueError(f"{name}: must be finite and > 0, got {float(values[bad][0])!r}")
    bad = ~(np.isfinite(scale_b) & (scale_b >= 0))
    if bad.any():
        raise ValueError(f"disturbance_scale: must be finite and >= 0, got {float(scale_b[bad][0])!r}")
    return eps_b, mu_b, scale_b, guard_b


def _co_margin(co_margin, eps_b, B: int) -> np.ndarray:
    """The default CO box's margin over max_t |q_d| (docs/model.md#2-assumptions-where-the-paper-is-silent):
    ``co_margin`` (B,), or each run's eps."""
    if co_margin is None:
        return eps_b
    margin = _per_run(co_margin, B, "co_margin")
    bad = ~(np.isfinite(margin) & (margin > 0))
    if bad.any():
        raise ValueError(f"co_margin: must be finite and > 0, got {float(margin[bad][0])!r}")
    return margin


def _check_bounds(bounds, B: int, n: int, algos, reference) -> tuple:
    """A given CO box as (B, n) arrays: Q_min < Q_max, q_d(0) inside for every CO run."""
    q_min = _per_run(bounds[0], B, "bounds.q_min", (n,))
    q_max = _per_run(bounds[1], B, "bounds.q_max", (n,))
    if not (np.all(np.isfinite(q_min)) and np.all(np.isfinite(q_max))):
        raise ValueError(f"bounds: must be finite, got q_min={q_min[0].tolist()}, q_max={q_max[0].tolist()}")
    if np.any(q_min >= q_max):
        b = int(np.flatnonzero(np.any(q_min >= q_max, axis=-1))[0])
        raise ValueError(f"bounds: need q_min < q_max, got q_min={q_min[b].tolist()}, q_max={q_max[b].tolist()}"
                         + (f" (run {b})" if B > 1 else ""))
    q0 = np.asarray(reference(np.float64(0.0))[0])
    outside = np.any((q0 <= q_min) | (q0 >= q_max), axis=-1) & (np.asarray(algos) == "co")
    if outside.any():
        b = int(np.flatnonzero(outside)[0])
        raise ValueError(f"bounds: q_d(0)={q0.tolist()} is outside the CO box of run {b}: "
                         f"[{q_min[b].tolist()}, {q_max[b].tolist()}]")
    return q_min, q_max


def _law_sizes(law, gamma_p, gamma_d, q_cutoff) -> list:
    """The batch sizes that the learning law's arguments imply."""
    sizes = [] if isinstance(law, str) or hasattr(law, "step") else [len(law)]
    sizes += [_leading(g, 2) for g in (gamma_p, gamma_d) if g is not None]
    return sizes + ([] if q_cutoff is None else [_leading(_cutoffs(q_cutoff), 0)])


def _cutoffs(q_cutoff) -> np.ndarray:
    """``q_cutoff`` as floats, NaN for a run without a filter (None)."""
    if np.ndim(q_cutoff) == 0:
        return np.asarray(np.nan if q_cutoff is None else q_cutoff, dtype=np.float64)
    return np.asarray([np.nan if c is None else c for c in q_cutoff], dtype=np.float64)


def _law_part(law, gamma_p, gamma_d, q_cutoff, q_order, B: int, n: int, dt_eff: float, N: int,
              model_based: ModelBasedParams, diagonal: bool, dtype: str) -> tuple:
    """(law kinds present, LawParams, each run's law name, Q filter order or 0): the
    learning law's arguments checked (docs/laws.md)."""
    names = [law] if isinstance(law, str) or hasattr(law, "step") else list(law)
    if not names:
        raise ValueError(f"law: name at least one of {list(LAWS.names())}")
    kinds, codes, names = kinds_and_codes(LAWS, names * B if len(names) == 1 else names)
    gammas = {}
    for key, g in (("gamma_p", gamma_p), ("gamma_d", gamma_d)):
        g = np.zeros((n, n)) if g is None else np.asarray(g, dtype=np.float64)
        if g.shape not in ((n, n), (B, n, n)):
            raise ValueError(f"{key}: expected shape {(n, n)} or {(B, n, n)}, got {g.shape}")
        bad = ~np.isfinite(g) | (g < 0)
        if bad.any():
            raise ValueError(f"{key}: entries must be finite and >= 0, got {float(g[bad][0])!r}")
        gammas[key] = np.broadcast_to(g, (B, n, n))
    pd = any(isinstance(k, PDLaw) for k in kinds)
    if pd and gamma_p is None and gamma_d is None:
        raise ValueError("law: the 'pd' law needs gamma_p or gamma_d (or both)")
    pd_diagonal = all(np.array_equal(g, g * np.eye(n)) for g in gammas.values())
    kinds = tuple(ModelBasedLaw(diagonal=diagonal) if isinstance(k, ModelBasedLaw)
                  else PDLaw(diagonal=pd_diagonal) if isinstance(k, PDLaw) else k for k in kinds)
    q_order, q = _q_part(q_cutoff, q_order, B, dt_eff, N, dtype)
    p = LawParams(law=jnp.asarray(codes, jnp.int32), model_based=model_based,
                  pd=PDParams(Gp=_nested(gammas["gamma_p"], dtype), Gd=_nested(gammas["gamma_d"], dtype)) if pd else None,
                  q=q)
    return kinds, p, names, q_order


def _q_part(q_cutoff, q_order, B: int, dt_eff: float, N: int, dtype: str) -> tuple:
    """(order or 0, QParams or None): the Q filter's cutoffs checked against (0, Nyquist)."""
    if isinstance(q_order, bool) or q_order not in q_filter.ORDERS:
        raise ValueError(f"q_order: must be one of {list(q_filter.ORDERS)}, got {q_order!r}")
    if q_cutoff is None:
        return 0, None
    cut = _per_run(_cutoffs(q_cutoff), B, "q_cutoff")
    nyquist = 0.5 / dt_eff
    given = ~np.isnan(cut)
    bad = given & ~(np.isfinite(cut) & (cut > 0) & (cut < nyquist))
    if bad.any():
        raise ValueError(f"q_cutoff: must be in (0, Nyquist 1/(2 dt_eff) = {nyquist:g} Hz), got {float(cut[bad][0])!r}")
    if not given.any():
        return 0, None
    if N + 1 <= q_filter.edge(q_order):
        raise ValueError(f"q_cutoff: the Q filter needs more than {q_filter.edge(q_order)} samples, got N + 1 = {N + 1}")
    return int(q_order), q_filter.params(q_order, cut, dt_eff, dtype)


def _trial_level_arm(kinds, real: dict, torque_limit) -> None:
    """A trial-level law (gradient, norm_optimal) linearises the smooth trial, which models
    the encoder's measured error but not these options (docs/laws.md#with-measurement-noise)."""
    if not any(k.trial_level for k in kinds):
        return
    v = real["variation"]
    for bad, key in ((v.amplitude, "eta_amplitude_sigma"), (v.torque, "noise_torque_sigma"),
                     (v.initial, "initial_error_sigma"), (real["timing"].digital, "control_period"),
                     (torque_limit is not None, "torque_limit"),
                     (real["actuator"].rate, "torque_rate_limit")):
        if bad:
            raise ValueError(f"{key}: a trial-level law (gradient, norm_optimal) learns along the trial its "
                             f"linearisation models, which has no {key} (only the encoder's noise is allowed)")


def _trial_level_part(kinds, p: LawParams, B: int, n: int, beta, weight_q, weight_r, cg_tol, cg_maxiter,
                      law_params, dtype: str) -> tuple:
    """(law kinds, LawParams): the gradient and norm-optimal laws' parameters and the
    registered laws' own (``law_params``), checked (docs/laws.md)."""
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    beta_b = _per_run(beta, B, "beta")
    bad = ~(np.isfinite(beta_b) & (beta_b >= 0))
    if bad.any():
        raise ValueError(f"beta: must be finite and >= 0, got {float(beta_b[bad][0])!r}")
    weights = {}
    for key, w in (("weight_q", weight_q), ("weight_r", weight_r)):
        weights[key] = _per_run(w, B, key)
        bad = ~(np.isfinite(weights[key]) & (weights[key] > 0))
        if bad.any():
            raise ValueError(f"{key}: must be finite and > 0, got {float(weights[key][bad][0])!r}")
    if isinstance(cg_tol, bool) or not (isinstance(cg_tol, (int, float, np.floating)) and np.isfinite(cg_tol)
                                        and cg_tol > 0):
        raise ValueError(f"cg_tol: must be finite and > 0, got {cg_tol!r}")
    cg_maxiter = check_positive_int(cg_maxiter, "cg_maxiter")
    kinds = tuple(NormOptimalLaw(cg_tol=float(cg_tol), cg_maxiter=cg_maxiter) if isinstance(k, NormOptimalLaw)
                  else k for k in kinds)
    law_params = {} if law_params is None else law_params
    if not isinstance(law_params, dict):
        raise ValueError(f"law_params: expected a dict of law names to parameters, got {law_params!r}")
    names = {k.name for k in kinds}
    for name in law_params:
        if name not in names:
            raise ValueError(f"law_params: {name!r} is not a law of the batch {sorted(names)}")
    custom = {k.name: k.params(law_params.get(k.name), B, n, dtype) for k in kinds
              if type(k) not in (ModelBasedLaw, PDLaw, GradientLaw, NormOptimalLaw)}
    custom = {k: v for k, v in custom.items() if v is not None}
    p = p._replace(
        gradient=GradientParams(beta=f(beta_b)) if any(isinstance(k, GradientLaw) for k in kinds) else None,
        norm_optimal=NormOptimalParams(weight_q=f(weights["weight_q"]), weight_r=f(weights["weight_r"]))
        if any(isinstance(k, NormOptimalLaw) for k in kinds) else None,
        custom=custom or None)
    return kinds, p
# --- the real arm: actuator limits, encoder, trial-varying disturbances, seeds ---------
# (docs/robust.md; components/actuator.py, sensor.py, variation.py, randomness.py)


def _per_joint(value, B: int, n: int, name: str, allow_inf: bool = False) -> np.ndarray:
    """A number, n numbers or (B, n) as a (B, n) float array, each finite (or +inf) and >= 0."""
    a = np.asarray(value, dtype=np.float64)
    if a.shape in ((), (n,)):
        a = np.broadcast_to(a, (B, n)).copy()
    elif a.shape != (B, n):
        raise ValueError(f"{name}: expected a number, {n} numbers or shape {(B, n)}, got shape {a.shape}")
    ok = (np.isfinite(a) | (allow_inf & np.isposinf(a))) & (a >= 0) if allow_inf else np.isfinite(a) & (a >= 0)
    if not ok.all():
        raise ValueError(f"{name}: must be {'>= 0 (inf: no limit)' if allow_inf else 'finite and >= 0'}, "
                         f"got {float(a[~ok][0])!r}")
    return a


def _seeds(seed, B: int) -> np.ndarray:
    """Each run's integer seed (B,), checked."""
    a = np.asarray(seed)
    if a.dtype == bool or not np.issubdtype(a.dtype, np.integer) or a.shape not in ((), (B,)):
        raise ValueError(f"seed: must be an integer or {B} integers, got {seed!r}")
    a = np.broadcast_to(a, (B,)).astype(np.int64)
    if ((a < 0) | (a >= 2 ** 32)).any():
        raise ValueError(f"seed: must be in [0, 2**32), got {int(a[(a < 0) | (a >= 2 ** 32)][0])!r}")
    return a


def _lowpass(cutoff, B: int, dt_eff: float, N: int, name: str, dtype: str):
    """The order-2 zero-phase Butterworth at ``cutoff`` [Hz] (B,) in (0, Nyquist)."""
    cut = _per_run(cutoff, B, name)
    nyquist = 0.5 / dt_eff
    bad = ~(np.isfinite(cut) & (cut > 0) & (cut < nyquist))
    if bad.any():
        raise ValueError(f"{name}: must be in (0, Nyquist 1/(2 dt_eff) = {nyquist:g} Hz), got {float(cut[bad][0])!r}")
    if N + 1 <= q_filter.edge(2):
        raise ValueError(f"{name}: the low-pass needs more than {q_filter.edge(2)} samples, got N + 1 = {N + 1}")
    return q_filter.params(2, cut, dt_eff, dtype)


def _real_arm(B, n, N, dt_eff, dtype, limits, sensor, sensor_sigma, sensor_quantum, derivative,
              savgol_window, savgol_order, derivative_cutoff, seed, eta_amplitude_sigma, noise_torque_sigma,
              noise_torque_cutoff, initial_error_sigma) -> dict:
    """The kinds and per-run leaves of the actuator, the sensor, the trial-varying
    disturbances and the seeds; every option off gives the paper's (nothing compiled)."""
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    joints = lambda a: tuple(f(a[:, i]) for i in range(n))  # noqa: E731
    params, out = {}, {}
    torque_limit, rate_limit = limits
    if torque_limit is None and rate_limit is None:
        out["actuator"] = actuator_.Ideal()
    else:  # (components/actuator.py) a rate limit r: each sample's torque within r dt_eff of the last
        inf = np.full((B, n), np.inf)
        out["actuator"] = actuator_.Saturating(rate=rate_limit is not None)
        params["actuator"] = actuator_.ActuatorParams(
            tau_max=joints(inf if torque_limit is None else _per_joint(torque_limit, B, n, "torque_limit", allow_inf=True)),
            rate_step=None if rate_limit is None else joints(
                _per_joint(rate_limit, B, n, "torque_rate_limit", allow_inf=True) * dt_eff))
    if sensor not in ("exact", "encoder"):
        raise ValueError(f"sensor: unknown name {sensor!r}; expected one of ['exact', 'encoder']")
    sigma = _per_joint(sensor_sigma, B, n, "sensor_sigma")
    quantum = _per_joint(sensor_quantum, B, n, "sensor_quantum")
    if sensor == "exact":
        if sigma.any() or quantum.any():
            raise ValueError("sensor: sensor_sigma and sensor_quantum need sensor='encoder', got 'exact'")
        out["sensor"] = ExactSensor()
    else:
        if derivative not in DERIVATIVES:
            raise ValueError(f"derivative: unknown name {derivative!r}; expected one of {list(DERIVATIVES)}")
        window = check_positive_int(savgol_window, "savgol_window")
        order = check_positive_int(savgol_order, "savgol_order")
        if derivative == "savgol" and not (window % 2 == 1 and 2 <= order < window <= N + 1):
            raise ValueError(f"savgol_window: must be odd, > savgol_order={order} >= 2 and <= N + 1 = {N + 1}, "
                             f"got {window!r}")
        lowpass = None
        if derivative == "lowpass":
            if derivative_cutoff is None:
                raise ValueError("derivative_cutoff: the 'lowpass' derivative needs a cutoff [Hz], got None")
            lowpass = _lowpass(derivative_cutoff, B, dt_eff, N, "derivative_cutoff", dtype)
        if N + 1 < 3:
            raise ValueError(f"sensor: the encoder's rates need N + 1 >= 3 samples, got {N + 1}")
        out["sensor"] = Encoder(derivative=derivative, window=window, polyorder=order, quantised=bool(quantum.any()))
        params["sensor"] = SensorParams(sigma=joints(sigma), quantum=joints(quantum), lowpass=lowpass)
    amp = _per_run(eta_amplitude_sigma, B, "eta_amplitude_sigma")
    if not (np.isfinite(amp) & (amp >= 0)).all():
        raise ValueError(f"eta_amplitude_sigma: must be finite and >= 0, got {float(amp[~(amp >= 0)][0])!r}")
    w = _per_joint(noise_torque_sigma, B, n, "noise_torque_sigma")
    q0 = _per_joint(initial_error_sigma, B, n, "initial_error_sigma")
    if not (amp.any() or w.any() or q0.any()):
        out["variation"] = Repeating()
    else:
        lowpass = None
        if w.any():
            if noise_torque_cutoff is None:
                raise ValueError("noise_torque_cutoff: the noise torque needs a band [Hz], got None")
            lowpass = _lowpass(noise_torque_cutoff, B, dt_eff, N, "noise_torque_cutoff", dtype)
        out["variation"] = Varying(amplitude=bool(amp.any()), torque=bool(w.any()), initial=bool(q0.any()))
        gain = None
        if lowpass is not None:  # 1 / sqrt(2 B dt), B = 3 pi / (8 sqrt 2) f_c (components/variation.py)
            cut = _per_run(noise_torque_cutoff, B, "noise_torque_cutoff")
            gain = f(1.0 / np.sqrt(2.0 * (3.0 * np.pi / (8.0 * np.sqrt(2.0))) * cut * dt_eff))
        params["variation"] = VariationParams(amplitude=f(amp), torque=joints(w), torque_lowpass=lowpass,
                                              torque_gain=gain, initial=joints(q0))
    seeds = _seeds(seed, B)
    if out["sensor"].noisy or out["variation"].any:
        params["key"] = randomness.keys(seeds)
    out["params"] = params
    return out


def _timing_part(real: dict, B: int, N: int, dt_eff: float, T: float, dtype: str, control_period, input_delay,
                 velocity_cutoff) -> None:
    """The feedback's timing into ``real``: continuous (``control_period`` None), or a
    digital controller every ``control_period`` seconds (a multiple of dt_eff) with a
    per-run input delay of whole control samples."""
    if control_period is None:
        delay = np.asarray(input_delay)
        if np.any(delay != 0):
            raise ValueError(f"input_delay: needs a digital controller (control_period), got {input_delay!r}")
        real["timing"] = Continuous()
        return
    period = float(control_period)
    m = int(round(period / dt_eff))
    if not (np.isfinite(period) and m >= 1 and abs(m * dt_eff - period) <= 1e-3 * dt_eff):
        raise ValueError(f"control_period: must be a positive multiple of the step dt_eff = {dt_eff:g} s "
                         f"(to 0.1 % of a step), got {control_period!r}")
    period = m * dt_eff  # the effective period
    d = np.asarray(input_delay)
    if d.dtype == bool or not np.issubdtype(d.dtype, np.integer) or d.shape not in ((), (B,)) or np.any(d < 0):
        raise ValueError(f"input_delay: must be an integer >= 0 (control samples) or {B} of them, got {input_delay!r}")
    d = np.broadcast_to(d, (B,)).astype(np.int32)
    if d.max() * period > T:
        raise ValueError(f"input_delay: {int(d.max())} control samples of {period:g} s are longer than the trial "
                         f"T = {T:g} s")
    encoder = real["sensor"].noisy
    cut = np.zeros(B) if velocity_cutoff is None else _per_run(velocity_cutoff, B, "velocity_cutoff")
    if not (np.isfinite(cut) & (cut >= 0)).all():
        raise ValueError(f"velocity_cutoff: must be finite and >= 0 [Hz] (0: the plain difference), got {velocity_cutoff!r}")
    alpha = np.where(cut > 0, np.exp(-2.0 * np.pi * cut * m * dt_eff), 0.0)
    real["timing"] = Digital(period=m, max_delay=int(d.max()), estimate_velocity=encoder)
    real["params"]["timing"] = TimingParams(delay=jnp.asarray(d), alpha=jnp.asarray(alpha, dtype))
