"""A differentiable ILC trial: the engine's trial with its hard stop made smooth.

The engine's trial (:mod:`jilc.engine.trial`, docs/model.md#4-one-trial) stops at
the first sample j* that violates the run's constraint and learns on the samples
before it: a step function of the gains, whose gradient is zero or undefined. The
surrogate trial here computes the same closed loop (3.1), disturbance (3.7) and
learning update (3.2) on its own sample grid (usually coarser: ``dt`` = 5e-3, one RK4
step per sample), with three changes (docs/model.md#12-the-gain-tuner):

* **Smooth stop.** Each sample gets a constraint margin m_j (BEA: eps - ||e_j||;
  CO: the distance of the closest joint to its box, min_i min(Q_max,i - q_i,
  q_i - Q_min,i); ilc: none). The learning update of sample j is weighted by
  w_j = sigmoid(min_{l <= j} m_l / tau): the weight that the trial
  is still running at j (tau = ``sharpness`` [rad]; tau -> 0 gives the engine's rule:
  w_j = 1 for j < j*, else 0). The state is not frozen: it integrates on to T.
* **Soft cut count.** 1 - w_N, the weight of the trial having been cut, is the
  penalty for leaving the constraint.
* **Smooth error.** log S with S = (mean over samples and joints of |e_i(t_j)|^p)^(1/p),
  a soft max of the error for p = ``softmax_power`` (the goal (3.6) is a max).

Everything is plain JAX on the dynamics' building blocks (:mod:`jilc.model.dynamics`:
``chain_kinematics``, ``mass_matrix_entries``, ``rnea_entries``, ``friction_entries``;
the solve of :mod:`jilc.model._linalg`) and the classic RK4 tableau of
:mod:`jilc.engine.integrate`, over a ``lax.scan`` of the samples (and of the RK4
stages within one), so reverse mode differentiates it. Where no run is cut (``ilc``)
its trials are the engine's to rounding (tests/test_tune.py). The per-run arrays of
the samples are (B, n); inside a stage every entry is a (B,) array, as in the engine.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import BEA, CO
from ..engine.integrate import RK4_NODES
from ..model import _linalg as la
from ..model import dynamics as dyn
from ..model.robot import Robot

__all__ = ["SurrogateSettings", "Problem", "Iterate", "make_trial", "run_iterations", "link_parts", "NO_MARGIN"]

NO_MARGIN = 1e3  # [rad] the margin of an unconstrained (ilc) run: its weight is 1
_TINY = 1e-24  # keeps sqrt and log smooth at a zero error (trial 0 starts on q_d)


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
    mass). The dynamics are linear in each link's mass and inertia, so the batch is
    computed from the n one-link parts of the nominal robot, each a compile-time
    constant whose structural zeros fold (per-run robot fields would not fold, and
    the reverse pass would compile 2-3x slower).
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

    @property
    def batch(self) -> int:
        return int(np.shape(self.algorithm)[0])

    @property
    def n(self) -> int:
        return int(np.shape(self.q_min)[-1])


def link_parts(robot: Robot) -> list:
    """The n one-link robots of ``robot``: link i's mass and inertia, the others' zero
    (their sum is ``robot`` for every mass-linear quantity: A(q), the RNEA torques)."""
    parts = []
    for i in range(robot.n):
        keep = np.arange(robot.n) == i
        parts.append(robot._replace(masses=np.where(keep, robot.masses, 0.0),
                                    inertias=np.where(keep[:, None, None], robot.inertias, 0.0),
                                    viscous=np.zeros_like(robot.viscous), coulomb=np.zeros_like(robot.coulomb)))
    return parts


class Iterate(NamedTuple):
    """What one surrogate trial reports per run."""

    log_error: jax.Array  # (B,) log of the soft max of |e_i(t_j)|
    cut: jax.Array  # (B,) soft cut weight 1 - w_N in [0, 1]
    max_abs_error: jax.Array  # (B,) the hard max of |e_i(t_j)| (not differentiated)


def _matvec(M, x) -> list:
    """M x for nested M and a list x (entries (B,) or constants)."""
    return [la.total(la.mul(M[i][k], x[k]) for k in range(len(x))) for i in range(len(M))]


def _grid(T: float, dt: float) -> tuple:
    N = max(int(round(T / dt)), 1)
    return N, T / N


def make_trial(problem: Problem, s: SurrogateSettings):
    """``trial(gains, u) -> (u_next, Iterate)`` for the runs of ``problem``.

    ``gains`` is a dict Kp, Kv, Lp, Lv of per-joint diagonals, each (n,) or (B, n);
    ``u`` is the feed-forward (N + 1, B, n) on the surrogate's sample grid.
    """
    N, h_sample = _grid(problem.T, s.dt)
    h = h_sample / s.substeps
    n, B = problem.n, problem.batch
    robot, estimate = problem.robot, problem.estimate
    factors = np.asarray(problem.mass_factors, np.float64)
    nominal = bool(np.all(factors == 1.0))  # then the robot itself, folded whole
    parts = [] if nominal else link_parts(robot)
    f = [jnp.asarray(factors[:, i]) for i in range(n)]
    is_bea = jnp.asarray(problem.algorithm == BEA)
    is_co = jnp.asarray(problem.algorithm == CO)
    eps = jnp.asarray(problem.eps)
    q_min, q_max = jnp.asarray(problem.q_min), jnp.asarray(problem.q_max)
    scale = jnp.asarray(problem.disturbance_scale)
    tau = s.sharpness

    def closed_loop(t, q, qd, u_j, g):
        """True q'' under u_j + feedback (3.1) + disturbance (3.7), and the terms of (3.2).

        Nested entries, each (B,) (as the engine's stage, docs/model.md#4-one-trial):
        the robot's A(q) and RNEA torques are summed from its one-link parts.
        """
        q_d, qd_d, qdd_d = (la.unstack_vector(x, n) for x in problem.reference(t))
        eta = [scale * x for x in la.unstack_vector(problem.disturbance(t), n)]
        chain = dyn.chain_kinematics(robot, q)
        if nominal:
            A = dyn.mass_matrix_entries(robot, chain)
            bias = dyn.rnea_entries(robot, chain, qd, None, gravity=True)
        else:
            A = [[0.0] * n for _ in range(n)]
            bias = [0.0] * n
            for i, part in enumerate(parts):
                Ai = dyn.mass_matrix_entries(part, chain)
                bi = dyn.rnea_entries(part, chain, qd, None, gravity=True)
                A = [[la.add(A[r][c], la.mul(f[i], Ai[r][c])) for c in range(n)] for r in range(n)]
                bias = [la.add(bias[r], la.mul(f[i], bi[r])) for r in range(n)]
        fric = dyn.friction_entries(robot, qd)
        Ahat = dyn.mass_matrix_entries(estimate, dyn.chain_kinematics(estimate, q))
        e = [q_d[i] - q[i] for i in range(n)]
        ed = [qd_d[i] - qd[i] for i in range(n)]
        fb = _matvec(Ahat, [qdd_d[i] + g["Kv"][i] * ed[i] + g["Kp"][i] * e[i] for i in range(n)])  # (3.1)
        torque = [0.0] * n if problem.acceleration else eta
        rhs = [la.sub(la.sub(u_j[i] + fb[i] + torque[i], bias[i]), fric[i]) for i in range(n)]
        qdd = la.spd_solve(A, rhs)
        if problem.acceleration:  # the torque A(q) eta: q'' gains eta itself
            qdd = [qdd[i] + eta[i] for i in range(n)]
        return qdd, Ahat, e, ed, qdd_d

    nodes = RK4_NODES  # c_r of the classic RK4 tableau (jilc.engine.integrate)
    a_next = (0.5, 0.5, 1.0, 0.0)  # a_{r+1,r}: stage r+1 starts at y0 + a h k_r
    b = jnp.asarray((1.0, 2.0, 2.0, 1.0)) / 6.0  # weights b_r

    def sample(g, carry, xs):
        """Sample j: the learning update's terms at x_j, then ``substeps`` RK4 steps (ZOH of u_j).

        The 4 x substeps stage evaluations run in a ``lax.scan`` over the stages, so the
        closed loop is traced and compiled once (written out, each stage is another copy
        of the dynamics in the compiled code, and the reverse pass's compile time grows
        with it). Stage 0 is x_j itself: its q'' is the q''_j of (3.2).
        """
        q, qd = carry
        t, u_row = xs
        u_j = la.unstack_vector(u_row, n)
        zero = tuple(jnp.zeros_like(x) for x in q)
        c_of = jnp.asarray(nodes)
        a_of = jnp.asarray(a_next)

        def stage(c, r):
            y0, y, acc, learn = c
            m, i = r // 4, r % 4
            qdd, Ahat, e, ed, qdd_d = closed_loop(t + (m + c_of[i]) * h, list(y[0]), list(y[1]), u_j, g)
            k = (y[1], tuple(qdd))
            acc = tuple(tuple(acc[p][j] + b[i] * k[p][j] for j in range(n)) for p in range(2))
            end = i == 3
            y0 = tuple(tuple(jnp.where(end, y0[p][j] + h * acc[p][j], y0[p][j]) for j in range(n))
                       for p in range(2))
            y = tuple(tuple(jnp.where(end, y0[p][j], y0[p][j] + a_of[i] * h * k[p][j]) for j in range(n))
                      for p in range(2))
            acc = tuple(tuple(jnp.where(end, 0.0, acc[p][j]) for j in range(n)) for p in range(2))
            # the learning update's terms at x_j (stage 0 only)
            step = _matvec(Ahat, [qdd_d[j] - qdd[j] + g["Lv"][j] * ed[j] + g["Lp"][j] * e[j]
                                  for j in range(n)])  # (3.2)
            learn = tuple(tuple(jnp.where(r == 0, new, old) for new, old in zip(news, olds))
                          for news, olds in zip((step, e), learn))
            return (y0, y, acc, learn), None

        init = ((q, qd), (q, qd), (zero, zero), (zero, zero))
        (y, _, _, (step, e)), _ = jax.lax.scan(stage, init, jnp.arange(4 * s.substeps))
        norm_e = jnp.sqrt(sum(x * x for x in e) + _TINY)
        box = q_max[:, 0] - q[0]
        for j in range(n):
            box = jnp.minimum(box, jnp.minimum(q_max[:, j] - q[j], q[j] - q_min[:, j]))
        margin = jnp.where(is_bea, eps - norm_e, jnp.where(is_co, box, NO_MARGIN))
        return y, (jnp.stack(step, -1), jnp.stack(e, -1), margin)

    def trial(gains, u):
        g = {k: la.unstack_vector(jnp.broadcast_to(jnp.asarray(v), (B, n)), n) for k, v in gains.items()}
        ts = jnp.arange(N + 1) * h_sample
        q0, qd0 = problem.reference(jnp.zeros(()))[:2]  # (3.4): every trial starts on x_d(0)
        carry = tuple(tuple(jnp.broadcast_to(x[i], (B,)) for i in range(n)) for x in (q0, qd0))
        body = lambda c, xs: sample(g, c, xs)
        if s.remat == "sample":
            body = jax.checkpoint(body)
        _, (step, e, margin) = jax.lax.scan(body, carry, (ts, u))
        # w_j = sigmoid(min_{l <= j} m_l / tau): the trial still runs at j (the hard rule as tau -> 0)
        log_w = jax.nn.log_sigmoid(jax.lax.cummin(margin, axis=0) / tau)  # (N+1, B)
        u_next = u + jnp.exp(log_w)[..., None] * step
        p = s.softmax_power
        log_e2 = jnp.log(e * e + _TINY)  # (N+1, B, n)
        flat = jnp.moveaxis(log_e2, 1, 0).reshape(B, -1)
        log_error = (jax.nn.logsumexp(0.5 * p * flat, axis=-1) - math.log(flat.shape[-1])) / p
        cut = -jnp.expm1(log_w[-1])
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
    def iteration(u, _):
        u_next, out = trial(gains, u)
        return u_next, out

    _, out = jax.lax.scan(iteration, u0, None, length=s.iterations)
    return out
