"""The gain tuner's differentiable trial: the engine's trial with its hard stop made smooth.

The engine's trial (:mod:`jilc.engine.trial`, docs/model.md#4-one-trial) stops at
the first sample j* that violates the run's constraint and learns on the samples
before it: a step function of the gains, whose gradient is zero or undefined. The
surrogate is the engine's smooth trial (:mod:`jilc.engine.smooth`: the same closed
loop (3.1), disturbance (3.7), RK4 and learning law (3.2)) on its own sample grid
(usually coarser: ``dt`` = 5e-3, one RK4 step per sample), with
(docs/model.md#12-the-gain-tuner):

* **Smooth stop.** The learning update of sample j is weighted by
  w_j = sigmoid(min_{l <= j} m_l / tau), m_l the run's stop-rule margin (BEA:
  eps - ||e_l||; CO: the distance of the closest joint to its box; ilc: none) and
  tau = ``sharpness`` [rad]; the state is not frozen: it integrates on to T.
* **Soft cut count.** 1 - w_N, the weight of the trial having been cut, is the
  penalty for leaving the constraint.
* **Smooth error.** log S with S = (mean over samples and joints of |e_i(t_j)|^p)^(1/p),
  a soft max of the error for p = ``softmax_power`` (the goal (3.6) is a max).

The config's actuator limits clip the command in the surrogate as in the engine, and
its sensor measures there too: with an encoder, trial k of the K reads the noise of
trial k (each run's key folded with k, as in the engine), the feedback sees the
noisy positions and the law learns from the measured samples. A quantised reading
passes the gradient straight through (:func:`jilc.engine.components.sensor.quantise`).

Where no run is cut (``ilc``) its trials are the engine's to rounding, and with a
sharp tau so are BEA's and CO's on a trial that is not cut (tests/test_tune.py,
tests/test_smooth.py).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import ALGORITHMS, prepare
from ..engine.components.feedback import FeedbackParams
from ..engine.components.laws import ModelBasedParams
from ..engine.gains import Gains
from ..engine.smooth import NO_MARGIN, smooth_trial
from ..model.robot import Robot, stack_robots

__all__ = ["SurrogateSettings", "Problem", "Iterate", "make_trial", "run_iterations", "scaled_robots", "NO_MARGIN"]

_TINY = 1e-24  # keeps the log smooth at a zero error (trial 0 starts on q_d)


@dataclasses.dataclass(frozen=True)
class SurrogateSettings:
    """How the differentiable trial runs (config keys ``tune.surrogate.*``)."""

    dt: float = 5e-3  # sample step of the surrogate (the engine's verdict uses sim.dt)
    substeps: int = 1  # RK4 steps per sample
    iterations: int = 8  # K: ILC iterations the objective runs through
    sharpness: float = 0.005  # tau [rad]: the sigmoid's width on the constraint margin
    softmax_power: float = 10.0  # p of the soft max of |e_i(t_j)|
    cut_penalty: float = 0.5  # weight of the soft cut count, per iteration
    remat: str = "iteration"  # jax.checkpoint per "iteration", or per "sample" too (less memory)

    def check(self, prefix: str = "tune.surrogate") -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"{prefix}.dt: must be finite and > 0, got {self.dt!r}")
        for key in ("substeps", "iterations"):
            v = getattr(self, key)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{prefix}.{key}: must be an integer >= 1, got {v!r}")
        if not (math.isfinite(self.sharpness) and self.sharpness > 0):
            raise ValueError(f"{prefix}.sharpness: must be finite and > 0, got {self.sharpness!r}")
        if not (math.isfinite(self.softmax_power) and self.softmax_power >= 1):
            raise ValueError(f"{prefix}.softmax_power: must be finite and >= 1, got {self.softmax_power!r}")
        if not (math.isfinite(self.cut_penalty) and self.cut_penalty >= 0):
            raise ValueError(f"{prefix}.cut_penalty: must be finite and >= 0, got {self.cut_penalty!r}")
        if self.remat not in ("iteration", "sample"):
            raise ValueError(f"{prefix}.remat: expected 'iteration' or 'sample', got {self.remat!r}")


class Problem(NamedTuple):
    """The B runs the objective averages over (plain arrays; B = algorithms x robots).

    Run b's true robot is ``robot`` with link i's mass and inertia x ``mass_factors[b, i]``
    (the same geometry and centres of mass: for homogeneous links, a link of another
    mass): the engine's model variants (:func:`scaled_robots`).
    """

    robot: Robot  # the nominal true robot (unbatched)
    mass_factors: np.ndarray  # (B, n) each run's link mass (and inertia) factors
    estimate: Robot  # shared, unbatched
    algorithm: np.ndarray  # (B,) int: the index into jilc.engine.batch.ALGORITHMS (ilc, bea, co)
    eps: np.ndarray  # (B,) BEA radius
    q_min: np.ndarray  # (B, n) CO box
    q_max: np.ndarray  # (B, n)
    disturbance_scale: np.ndarray  # (B,)
    acceleration: bool  # eta enters as a joint acceleration (True) or a joint torque (False)
    T: float
    reference: Callable  # t -> (q_d, q'_d, q''_d), each (..., n)
    disturbance: Callable  # t -> eta, (..., n)
    torque_limit: np.ndarray | None = None  # (B, n) |u + u_fb| limits (docs/robust.md); None: none
    measurement: tuple = ()  # the sensor's and the random draws' prepare options, (name, value) pairs

    @property
    def batch(self) -> int:
        return int(np.shape(self.algorithm)[0])

    @property
    def n(self) -> int:
        return int(np.shape(self.q_min)[-1])


def scaled_robots(robot: Robot, factors) -> Robot:
    """``robot`` with link i's mass and inertia x ``factors[b, i]``, stacked over b (B, ...)."""
    f = np.asarray(factors, np.float64)
    return stack_robots([robot._replace(masses=np.asarray(robot.masses) * fb,
                                        inertias=np.asarray(robot.inertias) * fb[:, None, None]) for fb in f])


class Iterate(NamedTuple):
    """What one surrogate trial reports per run."""

    log_error: jax.Array  # (B,) log of the soft max of |e_i(t_j)|
    cut: jax.Array  # (B,) soft cut weight 1 - w_N in [0, 1]
    max_abs_error: jax.Array  # (B,) the hard max of |e_i(t_j)| (not differentiated)


def _batch(problem: Problem, s: SurrogateSettings):
    """The engine's batch of the problem's runs on the surrogate's grid (gains: placeholders)."""
    n = problem.n
    algos = [ALGORITHMS[int(a)] for a in np.asarray(problem.algorithm)]
    with jax.ensure_compile_time_eval():  # concrete arrays, also when traced under the objective's jit
        return prepare(scaled_robots(problem.robot, problem.mass_factors), problem.estimate,
                       Gains(*[np.eye(n)] * 4), algos, dt=s.dt, substeps=s.substeps, eps=problem.eps,
                       bounds=(problem.q_min, problem.q_max), disturbance_scale=problem.disturbance_scale,
                       T=problem.T, reference=problem.reference, disturbance=problem.disturbance,
                       disturbance_placement="acceleration" if problem.acceleration else "torque",
                       torque_limit=problem.torque_limit,  # saturation inside the surrogate (clip)
                       **dict(problem.measurement))  # the encoder's noise and the draws, as the engine's


def _diagonal(g: list, n: int) -> tuple:
    """Per-joint gains (n entries (B,)) as a nested diagonal matrix (zeros fold)."""
    return tuple(tuple(g[i] if i == k else 0.0 for k in range(n)) for i in range(n))


def make_trial(problem: Problem, s: SurrogateSettings):
    """``trial(gains, u, k) -> (u_next, Iterate)`` for the runs of ``problem``.

    ``gains`` is a dict Kp, Kv, Lp, Lv of per-joint diagonals, each (n,) or (B, n);
    ``u`` is the feed-forward (N + 1, B, n) on the surrogate's sample grid; ``k`` the
    trial index (the draws of trial k with an encoder or a trial-varying disturbance).
    """
    batch = _batch(problem, s)
    st, p0 = batch.st, batch.p
    n, B, N = problem.n, problem.batch, batch.st.N

    def trial(gains, u, k=0):
        g = {k: [x[:, i] for i in range(n)] for k, v in gains.items()
             for x in [jnp.broadcast_to(jnp.asarray(v, st.dtype), (B, n))]}
        p = p0._replace(feedback=FeedbackParams(Kp=_diagonal(g["Kp"], n), Kv=_diagonal(g["Kv"], n)),
                        law=p0.law._replace(model_based=ModelBasedParams(Lp=_diagonal(g["Lp"], n), Lv=_diagonal(g["Lv"], n))))
        out = smooth_trial(st, p, tuple(u[..., i] for i in range(n)), s.sharpness,
                           remat_sample=s.remat == "sample",
                           trial=jnp.full((B,), k, jnp.int32) if st.draws else None)  # trial k's draws
        u_next = jnp.stack(out.u_next, axis=-1)  # (N+1, B, n)
        e = jnp.stack(out.e, axis=-1)
        p_soft = s.softmax_power
        log_e2 = jnp.log(e * e + _TINY)  # (N+1, B, n)
        flat = jnp.moveaxis(log_e2, 1, 0).reshape(B, -1)
        log_error = (jax.nn.logsumexp(0.5 * p_soft * flat, axis=-1) - math.log(flat.shape[-1])) / p_soft
        cut = -jnp.expm1(out.log_w[-1])
        hard = jax.lax.stop_gradient(jnp.max(jnp.abs(e), axis=(0, 2)))
        return u_next, Iterate(log_error, cut, hard)

    return trial, N


def run_iterations(problem: Problem, s: SurrogateSettings, gains) -> Iterate:
    """K = ``s.iterations`` surrogate trials from u_0 = 0; each field of the result (K, B).

    Reverse mode runs through a ``lax.scan`` over the iterations whose body is
    ``jax.checkpoint``-ed: only u_k is kept per iteration, and each trial's samples are
    recomputed once on the way back (with ``remat="sample"``, each sample's too).
    """
    trial, N = make_trial(problem, s)
    dtype = jnp.result_type(float)
    u0 = jnp.zeros((N + 1, problem.batch, problem.n), dtype)

    @jax.checkpoint
    def iteration(u, k):
        u_next, out = trial(gains, u, k)
        return u_next, out

    _, out = jax.lax.scan(iteration, u0, jnp.arange(s.iterations, dtype=jnp.int32))
    return out
