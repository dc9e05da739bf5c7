"""Gain tuning: optax Adam on the surrogate objective, several starts in one vmapped call.

:func:`tune_gains` optimises per-joint Kp, Kv, Lp, Lv (positive by construction, see
:mod:`jilc.tune.objective`) from ``starts`` starting points at once: the first is the
start set itself, the others random perturbations of it. Each objective evaluation
runs K surrogate ILC iterations (:mod:`jilc.tune.surrogate`) for every algorithm x
true robot (the nominal one and robots with link masses off by up to the
``mass_range``), all starts, algorithms and robots in one vmapped, compiled call.
Each start keeps the gains of its lowest objective; the ordinary engine
(:func:`jilc.run_ilc`) then runs every start's gains on the nominal robot and the one
with the fewest iterations wins. :func:`engine_table` is the verdict: gain sets x
algorithms x (nominal + other true robots) through the engine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import ALGORITHMS, prepare
from ..engine.gains import GAIN_FIELDS, Gains, stack_gains
from ..engine.loop import run_ilc
from ..model.robot import Robot, stack_robots
from .objective import diag_gains, gains_of, objective_terms
from .surrogate import Problem, SurrogateSettings

__all__ = ["TuneSettings", "CheckSettings", "TuneResult", "tune_gains", "mass_factors", "perturbed_robot", "engine_table",
           "EngineTable", "trials_of"]

# Per-compile XLA option of the objective: its reverse pass compiles 2-3x faster
# without LLVM's expensive passes and runs as fast (measured).
COMPILER_OPTIONS = {"xla_llvm_disable_expensive_passes": True}


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """How the tuner runs (config keys ``tune.*``)."""

    steps: int = 30  # Adam steps
    learning_rate: float = 0.1  # Adam's step size on the free parameters
    clip: float = 1.0  # each start's gradient clipped to this global norm
    starts: int = 3  # starting points (the first: the start set itself)
    start_spread: float = 0.5  # std of the random starts' free parameters (0: all the start set)
    seed: int = 0  # random starts and training robots
    robots: int = 4  # true robots the objective averages over (the first nominal)
    mass_range: tuple = (0.8, 1.2)  # each link mass (and inertia) of a true robot x U(low, high)
    surrogate: SurrogateSettings = SurrogateSettings()

    def check(self, prefix: str = "tune") -> None:
        for key in ("steps", "starts", "robots"):
            v = getattr(self, key)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{prefix}.{key}: must be an integer >= 1, got {v!r}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"{prefix}.learning_rate: must be finite and > 0, got {self.learning_rate!r}")
        if not (math.isfinite(self.clip) and self.clip > 0):
            raise ValueError(f"{prefix}.clip: must be finite and > 0, got {self.clip!r}")
        if not (math.isfinite(self.start_spread) and self.start_spread >= 0):
            raise ValueError(f"{prefix}.start_spread: must be finite and >= 0, got {self.start_spread!r}")
        check_mass_range(self.mass_range, f"{prefix}.mass_range")
        self.surrogate.check(f"{prefix}.surrogate")


@dataclasses.dataclass(frozen=True)
class CheckSettings:
    """The engine's verdict (config keys ``tune.check.*``)."""

    robots: int = 8  # true robots besides the nominal one, drawn from tune.mass_range
    seed: int = 12345  # their draw (not the training robots')

    def check(self, prefix: str = "tune.check") -> None:
        if not (isinstance(self.robots, int) and not isinstance(self.robots, bool) and self.robots >= 0):
            raise ValueError(f"{prefix}.robots: must be an integer >= 0, got {self.robots!r}")


def check_mass_range(r, key: str) -> tuple:
    """(low, high) of a mass-factor range; a one-line ValueError naming ``key`` otherwise."""
    try:
        low, high = (float(x) for x in r)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: expected [low, high], got {r!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{key}: must be finite, got [{low}, {high}]")
    if low > high:
        raise ValueError(f"{key}: the range [{low}, {high}] is empty (low > high)")
    if low <= 0:
        raise ValueError(f"{key}: mass factors must be > 0, got [{low}, {high}]")
    return low, high


def mass_factors(count: int, mass_range, seed: int, n: int, nominal_first: bool = True) -> np.ndarray:
    """(count, n) link mass factors: U(low, high) per link, the first row 1 (the nominal
    robot) if ``nominal_first``."""
    low, high = check_mass_range(mass_range, "mass_range")
    f = np.random.default_rng(seed).uniform(low, high, (count, n))
    if nominal_first:
        f[0] = 1.0
    return f


def perturbed_robot(robot: Robot, factors) -> Robot:
    """``robot`` with link i's mass and inertia x ``factors[..., i]`` (fields (B, ...) for
    factors (B, n)): for homogeneous links, the same arm with other link masses."""
    f = np.asarray(factors, np.float64)
    if f.ndim == 1:
        return robot._replace(masses=robot.masses * f, inertias=robot.inertias * f[:, None, None])
    return stack_robots([perturbed_robot(robot, row) for row in f])


class TuneResult(NamedTuple):
    """What :func:`tune_gains` returns."""

    gains: Gains  # the chosen gains, (n, n) diagonal matrices
    start: int  # the start they came from
    start_gains: list  # each start's best gains (Gains)
    objective: np.ndarray  # (steps + 1, starts) the objective before each step and at the end
    best_objective: np.ndarray  # (starts,) each start's lowest objective
    engine_iterations: np.ndarray  # (starts, A) the engine's count of each start's gains (nominal)
    engine_converged: np.ndarray  # (starts, A)
    engine_trials: int  # engine trials the choice among the starts used
    surrogate_trials: int  # surrogate trials: value-and-gradient calls x K x (starts x B) runs
    seconds: float  # wall time, compile included
    compile_seconds: float


def trials_of(result) -> int:
    """Engine trials an :class:`IlcResult` ran (trial 0 included)."""
    return int(np.sum(result.iterations + 1))


def _problem(robot, estimate, algorithms, factors, run_kwargs) -> Problem:
    """The objective's runs: algorithms x true robots, checked by the engine's prepare."""
    A, R = len(algorithms), len(factors)
    algos = [a for a in algorithms for _ in range(R)]
    args = {k: v for k, v in run_kwargs.items() if k in _PREPARE_KEYS}
    batch = prepare(robot, estimate, Gains(*[np.eye(robot.n)] * 4), algos, **args)
    places = set(batch.placements)
    if places - {"torque", "acceleration"} or len(places) > 1:
        raise ValueError(f"disturbance_placement: the surrogate takes one of 'torque' or 'acceleration', "
                         f"got {sorted(places)}")
    return Problem(robot=robot, mass_factors=np.tile(factors, (A, 1)), estimate=estimate,
                   algorithm=np.asarray([ALGORITHMS.index(a) for a in algos]), eps=batch.eps,
                   q_min=batch.q_min, q_max=batch.q_max, disturbance_scale=batch.disturbance_scale,
                   acceleration=places == {"acceleration"}, T=float(args.get("T", 2 * math.pi)),
                   reference=args.get("reference", batch.st.reference),
                   disturbance=args.get("disturbance", batch.st.disturbance),
                   torque_limit=None if not batch.st.actuator.limits else
                   np.stack([np.asarray(x, np.float64) for x in batch.p.actuator.tau_max], axis=-1),
                   measurement=tuple((k, run_kwargs[k]) for k in MEASUREMENT_KEYS if k in run_kwargs))


# the sensor and the random draws, which the surrogate measures with as the engine does
MEASUREMENT_KEYS = ("sensor", "sensor_sigma", "sensor_quantum", "derivative", "savgol_window", "savgol_order",
                     "derivative_cutoff", "seed", "eta_amplitude_sigma", "noise_torque_sigma", "noise_torque_cutoff",
                     "initial_error_sigma")
_PREPARE_KEYS = ("dt", "substeps", "eps", "mu", "bounds", "disturbance_scale", "T", "divergence_guard",
                 "reference", "disturbance", "disturbance_placement", "co_margin", "dtype", "torque_limit",
                 *MEASUREMENT_KEYS)

_COMPILED: dict = {}  # fingerprint -> compiled value-and-gradient of the vmapped objective


def _fingerprint(problem: Problem, s: SurrogateSettings, start: dict, S: int) -> str:
    h = hashlib.sha256()
    for x in (*problem.robot, *problem.estimate, problem.mass_factors, problem.algorithm, problem.eps,
              problem.q_min, problem.q_max, problem.disturbance_scale, *start.values(),
              *(() if problem.torque_limit is None else (problem.torque_limit,))):
        h.update(np.ascontiguousarray(np.asarray(x, np.float64)).tobytes())
    h.update(repr((problem.acceleration, problem.T, id(problem.reference), id(problem.disturbance), s, S,
                   [(k, np.asarray(v).tolist() if not isinstance(v, str) else v) for k, v in problem.measurement]
                   )).encode())
    return h.hexdigest()


def value_and_grad_fn(problem: Problem, s: SurrogateSettings, start: dict, S: int):
    """The compiled (objective (S,), gradient (S, 4, n), Iterate (S, K, B)) of S parameter
    sets (S, 4, n), cached per problem (a test and a rerun reuse the compile)."""
    key = _fingerprint(problem, s, start, S)
    if key not in _COMPILED:
        def one(theta):
            (value, out), grad = jax.value_and_grad(objective_terms, has_aux=True)(theta, problem, s, start)
            return value, grad, out

        fn = jax.jit(jax.vmap(one))
        _COMPILED[key] = fn.lower(jnp.zeros((S, 4, problem.n))).compile(COMPILER_OPTIONS)
    return _COMPILED[key]


def tune_gains(robot: Robot, estimate: Robot, start: Gains, algorithms: Sequence[str] = ("bea", "co"),
               settings: TuneSettings = TuneSettings(), *, progress: Callable | None = None,
               select_max_iterations: int | None = None, **run_kwargs) -> TuneResult:
    """Tune per-joint gains for ``algorithms`` from the gain set ``start``.

    Args:
      robot, estimate: the nominal true robot and the estimate (unbatched).
      start: the gains theta = 0 stands for (diagonal; off-diagonal entries are dropped).
      algorithms: the objective averages over these x the true robots.
      settings: :class:`TuneSettings` (the surrogate's among them).
      progress: optional ``callback(step, objective (starts,))`` after every step.
      select_max_iterations: the engine's max_iterations choosing among the starts
        (default ``run_kwargs['max_iterations']`` or 100).
      run_kwargs: :func:`jilc.run_ilc`'s settings (dt, eps, mu, bounds, co_margin,
        disturbance_scale, disturbance_placement, ...): the surrogate takes eps, the
        CO box, the disturbance and T from them, the engine all of them.

    Returns:
      :class:`TuneResult`.
    """
    import optax

    t0 = time.perf_counter()
    settings.check()
    algorithms = [algorithms] if isinstance(algorithms, str) else list(algorithms)
    n = robot.n
    factors = mass_factors(settings.robots, settings.mass_range, settings.seed, n)
    with jax.enable_x64(True):
        problem = _problem(robot, estimate, algorithms, factors, run_kwargs)
        g0 = diag_gains(start)
        if any(np.any(v <= 0) for v in g0.values()):
            raise ValueError("tune.start: every gain of the start set must be > 0 (the tuner scales them)")
        S = settings.starts
        rng = np.random.default_rng(settings.seed + 1)
        theta = rng.normal(0.0, settings.start_spread, (S, 4, n))
        theta[0] = 0.0
        theta = jnp.asarray(theta)
        fn = value_and_grad_fn(problem, settings.surrogate, g0, S)
        compile_s = time.perf_counter() - t0
        opt = optax.apply_if_finite(optax.chain(optax.clip_by_global_norm(settings.clip),
                                                optax.adam(settings.learning_rate)), max_consecutive_errors=5)
        state = jax.vmap(opt.init)(theta)
        update = jax.jit(jax.vmap(opt.update))
        history, best_value, best_theta = [], np.full(S, np.inf), np.asarray(theta)
        for step in range(settings.steps + 1):
            value, grad, _ = fn(theta)
            value = np.asarray(value)
            history.append(value)
            better = np.isfinite(value) & (value < best_value)
            best_value = np.where(better, value, best_value)
            best_theta = np.where(better[:, None, None], np.asarray(theta), best_theta)
            if progress is not None:
                progress(step, value)
            if step == settings.steps:
                break
            updates, state = update(grad, state, theta)
            theta = optax.apply_updates(theta, updates)
        candidates = [_as_gains({f: np.asarray(v) for f, v in gains_of(jnp.asarray(t), g0).items()})
                      for t in best_theta]

    K_sel = select_max_iterations or int(run_kwargs.get("max_iterations", 100))
    sel = run_ilc(robot, estimate, stack_gains([c for c in candidates for _ in algorithms], n),
                  [a for _ in candidates for a in algorithms],
                  **{**run_kwargs, "max_iterations": K_sel})
    its = np.where(sel.converged, sel.iterations, K_sel).reshape(S, len(algorithms))
    order = np.lexsort((best_value, its.sum(axis=1)))  # fewest engine iterations, then lowest objective
    best = int(order[0])
    surrogate_trials = (settings.steps + 1) * settings.surrogate.iterations * S * problem.batch
    return TuneResult(gains=candidates[best], start=best, start_gains=candidates,
                      objective=np.stack(history), best_objective=best_value,
                      engine_iterations=sel.iterations.reshape(S, -1), engine_converged=sel.converged.reshape(S, -1),
                      engine_trials=trials_of(sel), surrogate_trials=int(surrogate_trials),
                      seconds=time.perf_counter() - t0, compile_seconds=compile_s)


def _as_gains(d: dict) -> Gains:
    return Gains(**{f: np.diag(np.asarray(d[f], np.float64)) for f in GAIN_FIELDS})


class EngineTable(NamedTuple):
    """The engine's verdict on gain sets: one row per (set, algorithm)."""

    rows: list  # dicts: set, algorithm, nominal, robots (list), mean, max, converged_all, trials
    robots: np.ndarray  # (R, n) the mass factors of the other true robots
    trials: int  # engine trials of the whole table


def engine_table(robot: Robot, estimate: Robot, sets: dict, algorithms: Sequence[str], factors,
                 **run_kwargs) -> EngineTable:
    """Each gain set of ``sets`` (name -> Gains, or (Gains, [algorithms])) x algorithms on
    the nominal robot and the robots of ``factors`` (R, n), in one :func:`jilc.run_ilc`
    batch. A run that does not converge counts ``max_iterations``."""
    factors = np.asarray(factors, np.float64).reshape(-1, robot.n)
    rows_f = np.vstack([np.ones((1, robot.n)), factors])  # nominal first
    runs = []
    for name, spec in sets.items():
        g, algos = (spec, algorithms) if isinstance(spec, Gains) else spec
        runs += [(name, a, g) for a in algos]
    R1 = len(rows_f)
    gains = stack_gains([g for _, _, g in runs for _ in range(R1)], robot.n)
    algos = [a for _, a, _ in runs for _ in range(R1)]
    robots = perturbed_robot(robot, np.tile(rows_f, (len(runs), 1)))
    res = run_ilc(robots, estimate, gains, algos, **run_kwargs)
    K = int(run_kwargs.get("max_iterations", 100))
    its = np.where(res.converged, res.iterations, K).reshape(len(runs), R1)
    conv = res.converged.reshape(len(runs), R1)
    trials = (res.iterations + 1).reshape(len(runs), R1)
    cuts = res.cut_trials.reshape(len(runs), R1)
    out = []
    for r, (name, a, _) in enumerate(runs):
        out.append(dict(set=name, algorithm=a, nominal=int(its[r, 0]), nominal_cuts=int(cuts[r, 0]),
                        robots=its[r, 1:].tolist(), mean=float(its[r, 1:].mean()) if R1 > 1 else float("nan"),
                        max=int(its[r, 1:].max()) if R1 > 1 else int(its[r, 0]),
                        converged_all=bool(conv[r].all()), trials=int(trials[r].sum())))
    return EngineTable(out, factors, trials_of(res))
