"""Constrained state-space ILC: BEA, CO and unconstrained ILC as batched trials.

One trial (SPEC section 3) is a single ``lax.scan`` over the N+1 samples of the
grid. At sample j the body

1. checks the constraint on the sampled state x_j (BEA hypercylinder, CO box, or
   none) and the divergence guard; the first violation sets j* and clears the
   run's ``alive`` mask, after which its state is frozen;
2. evaluates the control (3.1) + disturbance (3.7) and the true acceleration at
   x_j: this is both the first RK4 stage and the q''_j of the learning update
   (3.2), so learning costs no extra dynamics evaluation and no trajectory is
   stored;
3. emits u_{k+1}(t_j) = u_k(t_j) + alive * L(q_j)[...]  (3.2);
4. integrates to t_{j+1} with ``substeps`` RK4 steps, the feed-forward held at
   u_k(t_j) (zero-order hold).

Every run of a batch carries its own gains, algorithm, eps, box and disturbance
scale as array leaves, so a mixed batch compiles once. The iteration loop is a
Python loop around one jitted trial-and-update function: finished runs are
masked (their u and statistics frozen), nothing is recompiled across iterations.

Every per-run array below has the batch axis B last (e.g. q is a tuple of n
arrays of shape (B,)): each dynamics evaluation is then plain elementwise
arithmetic over the batch, which XLA fuses into one loop.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import _linalg as la
from . import dynamics as dyn
from .reference import desired as paper_desired
from .reference import disturbance as paper_disturbance
from .parallel import Placement, choose_devices
from .robot import Robot, validate_robot

__all__ = [
    "ALGORITHMS",
    "Gains",
    "IlcResult",
    "paper_gains",
    "stack_gains",
    "default_bounds",
    "run_ilc",
    "trace_count",
]

ALGORITHMS = ("ilc", "bea", "co")  # index = the code carried per run
DTYPES = ("float64", "float32")
_ILC, _BEA, _CO = 0, 1, 2
# Samples per chunk of a trial's scan: a trial ends at the first chunk boundary at
# which no run of the batch is alive, so a cut trial costs at most this many extra
# samples (and the sample axis on device is N + 1 rounded up to whole chunks).
CHUNK = 256
# Batches of at most SMALL_BATCH runs use chunks of SMALL_CHUNK samples. XLA's CPU
# runtime runs a loop body's kernels one after the other in the calling thread,
# without its dependency-graph executor, only when every buffer the body touches
# is at most 512 bytes; the scan's per-chunk slices of u are such buffers. Measured
# on one run: 2.1 us per sample with chunks of 256, 1.4 us with 16 (64: 2.4 us).
SMALL_BATCH, SMALL_CHUNK = 4, 16
# Substeps per sample written out in the trial's code; more run in a fori_loop, so
# that compile time does not grow with their number (written out: 4.8 s at 4
# substeps, 11 s at 10).
UNROLL_SUBSTEPS = 2


class Gains(NamedTuple):
    """Feedback (3.1) and learning (3.2) gains.

    Each field is (n,) (a diagonal), (n, n), or with a leading batch axis (B, n, n)
    (or (B, n) diagonals when B != n).
    """

    Kp: np.ndarray  # position feedback [1/s^2]
    Kv: np.ndarray  # velocity feedback [1/s]
    Lp: np.ndarray  # position learning [1/s^2]
    Lv: np.ndarray  # velocity learning [1/s]


_PAPER_GAINS = {
    "set1": dict(Kp=[120.0] * 3, Kv=[60.0] * 3, Lp=[100.0] * 3, Lv=[20.0] * 3),  # (3.8)
    "set2": dict(Kp=[150.0] * 3, Kv=[80.0] * 3, Lp=[70.0] * 3, Lv=[15.0] * 3),  # (3.11)
    "set3": dict(  # (3.12)
        Kp=[100.0, 120.0, 130.0], Kv=[20.0, 40.0, 60.0], Lp=[65.0, 70.0, 80.0], Lv=[15.0, 20.0, 45.0]
    ),
}


def paper_gains(name: str) -> Gains:
    """The paper's gain set "set1" (3.8), "set2" (3.11) or "set3" (3.12), as (3, 3) matrices."""
    if name not in _PAPER_GAINS:
        raise ValueError(f"gain_set: unknown name {name!r}; expected one of {sorted(_PAPER_GAINS)}")
    return Gains(**{k: np.diag(np.asarray(v)) for k, v in _PAPER_GAINS[name].items()})


def stack_gains(gains: Sequence[Gains], n: int | None = None) -> Gains:
    """Stack gain sets into one batched :class:`Gains` of (B, n, n) matrices."""
    gains = list(gains)
    if not gains:
        raise ValueError("stack_gains: need at least one gain set")
    if n is None:
        n = np.shape(gains[0].Kp)[-1]
    mats = [_gain_matrices(g, n) for g in gains]
    return Gains(*[np.concatenate([m[f] for m in mats]) for f in range(4)])


def _gain_matrix(value, n: int, name: str) -> np.ndarray:
    """(n,), (n, n), (B, n) or (B, n, n) -> (B, n, n) float64 (B = 1 if unbatched)."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 1 and a.shape == (n,):
        return np.diag(a)[None]
    if a.ndim == 2 and a.shape == (n, n):
        return a[None]
    if a.ndim == 2 and a.shape[1] == n:
        return np.stack([np.diag(row) for row in a])
    if a.ndim == 3 and a.shape[1:] == (n, n):
        return a
    raise ValueError(
        f"gains.{name}: expected shape (n,), (n, n), (B, n) or (B, n, n) with n={n}, got {a.shape}"
    )


def _gain_matrices(gains: Gains, n: int) -> list:
    return [_gain_matrix(getattr(gains, f), n, f) for f in Gains._fields]


def default_bounds(eps=0.3, T: float = 2.0 * math.pi, num: int = 100_001,
                   reference: Callable = paper_desired):
    """SPEC's CO box: Q_max_i = max_t |q_d,i(t)| + eps, Q_min = -Q_max. Returns (Q_min, Q_max).

    ``eps`` may be a scalar (boxes of shape (n,)) or an array (B,) (boxes (B, n));
    the maximum is taken over ``num`` points of [0, T] of ``reference``.
    """
    t = np.linspace(0.0, T, num)
    peak = np.max(np.abs(np.asarray(reference(t)[0], dtype=np.float64)), axis=0)
    q_max = peak + np.asarray(eps, dtype=np.float64)[..., None]
    return -q_max, q_max


class _Params(NamedTuple):
    """Per-run parameters, batch axis last. Entries are arrays of shape (B,)."""

    Kp: tuple  # n x n nested
    Kv: tuple
    Lp: tuple
    Lv: tuple
    algorithm: jax.Array  # (B,) int32 index into ALGORITHMS
    eps: jax.Array  # (B,) BEA radius
    mu: jax.Array  # (B,) accuracy goal
    q_min: tuple  # n x (B,)
    q_max: tuple  # n x (B,)
    disturbance_scale: jax.Array  # (B,)
    guard: jax.Array  # (B,) divergence guard on |q|, |q'|


class _TrialStats(NamedTuple):
    j_star: jax.Array  # (B,) int32, N+1 if not cut
    stop_joint: jax.Array  # (B,) int32, -1 if not cut
    max_abs_error: jax.Array  # (n, B) max over measured samples of |e_i|
    error_norm_max: jax.Array  # (B,) max over measured samples of ||e||_2
    diverged: jax.Array  # (B,) bool


class _Frozen:
    """A robot as a hashable compile-time constant (its parameters fold into the code)."""

    def __init__(self, robot: Robot):
        self.robot = Robot(*[np.asarray(x, dtype=np.float64) for x in robot])
        self._key = tuple((x.shape, x.tobytes()) for x in self.robot)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Frozen) and self._key == other._key


@dataclasses.dataclass(frozen=True)
class _Static:
    """What fixes shapes and code: Python values, hashed into the jit cache key."""

    n: int
    N: int
    dt_eff: float
    substeps: int
    shared_kinematics: bool
    diagonal_gains: bool  # every gain matrix of every run is diagonal
    tie: bool  # multi-output fusion of each stage (la.tie); False only to measure its effect
    dtype: str  # "float64" (default) or "float32": the on-device state, signals and u
    chunk: int  # samples per chunk of the trial's scan (a trial stops at the first chunk with no run alive)
    robot: _Frozen
    estimate: _Frozen
    reference: Callable
    disturbance: Callable

    @property
    def samples(self) -> int:
        """Length of the on-device sample axis: N + 1 rounded up to whole chunks."""
        return -(-(self.N + 1) // self.chunk) * self.chunk


def pad_samples(st: _Static, arrays) -> tuple:
    """Each (N+1, ...) host array of ``arrays`` as the device layout: zero samples
    appended up to (st.samples, ...), in the batch's dtype."""
    return tuple(jnp.asarray(np.pad(np.asarray(a), [(0, st.samples - np.shape(a)[0])] + [(0, 0)] * (np.ndim(a) - 1)),
                             st.dtype) for a in arrays)


def _mat(M, x, diagonal: bool = False):
    """M x for nested M; ``diagonal`` reads only M's diagonal (structurally diagonal gains)."""
    if diagonal:
        return [la.mul(M[i][i], x[i]) for i in range(len(x))]
    return [la.total(la.mul(M[i][k], x[k]) for k in range(len(x))) for i in range(len(M))]


def _make_trial(st: _Static):
    """Build the pure trial function for the static configuration ``st``."""
    n, h = st.n, st.dt_eff / st.substeps

    def signals(t):
        q_d, qd_d, qdd_d = st.reference(t)
        eta = st.disturbance(t)
        return ([q_d[..., i] for i in range(n)], [qd_d[..., i] for i in range(n)],
                [qdd_d[..., i] for i in range(n)], [eta[..., i] for i in range(n)])

    robot, estimate = st.robot.robot, st.estimate.robot

    def stage_signals(t, substeps):
        """signals() at t + m h / 2, m = 0 .. 2 substeps, in one small fusion."""
        sig = [signals(t + m * (0.5 * h)) for m in range(2 * substeps + 1)]
        return la.tie(sig) if st.tie else sig

    def acceleration(p, u_j, sig, q, qd, keep_Ahat=False, eta=None, extra=None):
        """True q'' under u_k(t_j) + feedback (3.1) + disturbance (3.7); also Ahat(q).

        ``sig`` holds the reference and disturbance at the stage time, ``signals(t)``;
        ``eta`` optionally the scaled disturbance of that time, from an earlier stage.

        The stage is one multi-output fusion (``la.tie``): kinematics, A(q), Ahat(q),
        the RNEA bias forces, the control and Cramer's rule up to its division are
        computed once, and only q'' in two parts (see ``la.adjugate_solve``), Ahat
        when the learning update needs it, the scaled disturbance, and ``extra``
        (values of the caller's that would otherwise be kernels of their own) are
        materialised. Returns (qdd, Ahat, (q_d, qd_d, qdd_d, e, ed), eta, extra).
        """
        q_d, qd_d, qdd_d, eta_t = sig  # signals(t) of the stage time
        if eta is None:
            eta = [p.disturbance_scale * eta_t[i] for i in range(n)]
        trig = [la.sincos(qi) for qi in q]
        chain = dyn._kinematics(robot, q, trig)
        chain_hat = chain if st.shared_kinematics else dyn._kinematics(estimate, q, trig)
        A = dyn._mass_matrix(robot, chain)
        Ahat = dyn._mass_matrix(estimate, chain_hat)
        e = [q_d[i] - q[i] for i in range(n)]
        ed = [qd_d[i] - qd[i] for i in range(n)]
        Kp_e, Kv_ed = _mat(p.Kp, e, st.diagonal_gains), _mat(p.Kv, ed, st.diagonal_gains)
        fb = _mat(Ahat, [qdd_d[i] + Kv_ed[i] + Kp_e[i] for i in range(n)])  # (3.1)
        bias = dyn._rnea(robot, chain, qd, None, gravity=True)
        fric = dyn._friction(robot, qd)
        rhs = [u_j[i] + fb[i] + eta[i] - bias[i] - fric[i] for i in range(n)]
        Ahat_low = la.lower(Ahat) if keep_Ahat else None
        if not st.tie:
            qdd = la.spd_solve(A, rhs)
        elif n <= 3:  # the fusion ends at x = num * r (Cramer), its consumers multiply
            num, r, Ahat_low, eta, extra = la.tie((*la.adjugate_solve(A, rhs), Ahat_low, eta, extra))
            qdd = [la.mul(x, r) for x in num]
        else:  # Cholesky: n square roots and divisions, each materialised by a tie
            A_low, rhs, Ahat_low, eta, extra = la.tie((la.lower(A), rhs, Ahat_low, eta, extra))
            qdd = la.tie(la.spd_solve(la.symmetric(A_low), rhs))
        Ahat = la.symmetric(Ahat_low) if keep_Ahat else None
        return qdd, Ahat, (q_d, qd_d, qdd_d, e, ed), eta, extra

    def rk4(p, u_j, sig, q, qd, k1, t):
        """``substeps`` classic RK4 steps of h from t_j = ``t``; ``k1`` is the first
        stage's q''.

        ``sig[m]`` are the signals at t_j + m h / 2 for the substeps written out:
        all of them up to UNROLL_SUBSTEPS substeps, else the first; the others run
        in a ``fori_loop`` (compile time independent of their number) and evaluate
        their own signals.
        """
        if st.substeps <= UNROLL_SUBSTEPS:
            for s in range(st.substeps):
                q, qd = rk4_step(p, u_j, sig[2 * s: 2 * s + 3], q, qd, k1 if s == 0 else None)
            return q, qd
        q, qd = rk4_step(p, u_j, sig[:3], q, qd, k1)

        def substep(s, state):
            sig_s = stage_signals(t + s.astype(st.dtype) * h, 1)
            q_s, qd_s = rk4_step(p, u_j, sig_s, list(state[0]), list(state[1]), None)
            return tuple(q_s), tuple(qd_s)

        q, qd = jax.lax.fori_loop(1, st.substeps, substep, (tuple(q), tuple(qd)))
        return list(q), list(qd)

    def rk4_step(p, u_j, sig, q, qd, a1=None):
        """One classic RK4 step of h; ``sig`` = the signals at its start, middle and end;
        ``a1`` the first stage's q'' when already known."""
        if a1 is None:
            a1 = acceleration(p, u_j, sig[0], q, qd)[0]
        v1 = qd
        q2 = [q[i] + 0.5 * h * v1[i] for i in range(n)]
        v2 = [qd[i] + 0.5 * h * a1[i] for i in range(n)]
        a2, _, _, eta, _ = acceleration(p, u_j, sig[1], q2, v2)
        q3 = [q[i] + 0.5 * h * v2[i] for i in range(n)]
        v3 = [qd[i] + 0.5 * h * a2[i] for i in range(n)]
        a3 = acceleration(p, u_j, sig[1], q3, v3, eta=eta)[0]  # same time as a2
        q4 = [q[i] + h * v3[i] for i in range(n)]
        v4 = [qd[i] + h * a3[i] for i in range(n)]
        a4 = acceleration(p, u_j, sig[2], q4, v4)[0]
        q = [q[i] + (h / 6.0) * (v1[i] + 2.0 * (v2[i] + v3[i]) + v4[i]) for i in range(n)]
        qd = [qd[i] + (h / 6.0) * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]) for i in range(n)]
        return q, qd

    def trial(p: _Params, u, active, record: bool, learn: bool = True):
        """One trial k for every run; returns (u_{k+1}, stats[, q trajectory]).

        With ``learn`` False the trial only measures (u_{k+1} is u_k, and no second
        feed-forward is allocated on device).

        Args:
          u: tuple of n arrays (N+1, B), the feed-forward u_k on the grid.
          active: (B,) bool; inactive runs are frozen from sample 0.
        """
        B = active.shape[0]
        q_d0, qd_d0, _, _ = signals(jnp.asarray(0.0, st.dtype))
        q0 = [jnp.broadcast_to(q_d0[i], (B,)) for i in range(n)]  # (3.4): x_k(0) = x_d(0)
        qd0 = [jnp.broadcast_to(qd_d0[i], (B,)) for i in range(n)]
        init = dict(
            q=q0, qd=qd0, alive=active,
            j_star=jnp.full((B,), st.N + 1, jnp.int32),
            stop_joint=jnp.full((B,), -1, jnp.int32),
            max_abs=[jnp.zeros((B,), st.dtype) for _ in range(n)],
            norm_max=jnp.zeros((B,), st.dtype),
            diverged=jnp.zeros((B,), bool),
            q_rec=q0,  # last measured sampled position (what the trajectory records)
        )

        # The carry travels packed: one float, one int and one bool array. The
        # sample's tie writes it in one fusion and one concatenate per dtype puts it
        # back in the loop's buffers (separate leaves cost one copy kernel each).
        floats = (("q", n), ("qd", n), ("max_abs", n), ("norm_max", 0), ("q_rec", n))
        ints, bools = ("j_star", "stop_joint"), ("alive", "diverged")

        def pack(c):
            rows = []
            for key, m in floats:
                rows += c[key] if m else [c[key]]
            return (jnp.stack(rows), jnp.stack([c[k] for k in ints]), jnp.stack([c[k] for k in bools]))

        def unpack(packed):
            F, I, L = packed
            c, r = {}, 0
            for key, m in floats:
                c[key] = [F[r + i] for i in range(m)] if m else F[r]
                r += max(m, 1)
            c.update({k: I[i] for i, k in enumerate(ints)})
            c.update({k: L[i] for i, k in enumerate(bools)})
            return c

        def body(packed, xs):
            c = unpack(packed)
            j, u_j = xs
            u_j = list(u_j)
            t = j.astype(st.dtype) * st.dt_eff
            sig = stage_signals(t, min(st.substeps, UNROLL_SUBSTEPS))  # time-only, every stage
            q, qd = c["q"], c["qd"]
            alive = c["alive"] & (j <= st.N)  # samples past N only pad the last chunk
            # ||e|| of the sampled state is materialised with the first stage (a square
            # root with several users would be a kernel of its own).
            norm_e = jnp.sqrt(sum((sig[0][0][i] - q[i]) ** 2 for i in range(n)))
            qdd, Ahat, (q_d, qd_d, qdd_d, e, ed), _, norm_e = acceleration(
                p, u_j, sig[0], q, qd, keep_Ahat=True, extra=norm_e)

            # Constraint check on the sampled state x_j (SPEC section 3).
            abs_e = [jnp.abs(ei) for ei in e]
            bea_cut = norm_e >= p.eps
            outside = [(q[i] <= p.q_min[i]) | (q[i] >= p.q_max[i]) for i in range(n)]
            co_cut = outside[0]
            for i in range(1, n):
                co_cut = co_cut | outside[i]
            cut = jnp.where(p.algorithm == _BEA, bea_cut, jnp.where(p.algorithm == _CO, co_cut, False))
            finite = jnp.isfinite(norm_e)
            within = jnp.ones_like(alive)
            for i in range(n):
                finite = finite & jnp.isfinite(qd[i]) & jnp.isfinite(qdd[i])
                within = within & (jnp.abs(q[i]) <= p.guard) & (jnp.abs(qd[i]) <= p.guard)
            # A finite state that violates the constraint is a cut, whatever its size;
            # a non-finite one, or one beyond the guard without a cut, is a divergence.
            cut = alive & cut & finite
            diverged = alive & ~cut & ~(finite & within)
            # Stop cause: BEA -> joint of largest |e_i|; CO -> lowest-index joint outside.
            # (argmax by a where-chain: no stacking in the hot path; first index on ties)
            bea_joint, largest = jnp.zeros_like(j, shape=alive.shape), abs_e[0]
            for i in range(1, n):
                bigger = abs_e[i] > largest
                bea_joint = jnp.where(bigger, i, bea_joint)
                largest = jnp.where(bigger, abs_e[i], largest)
            co_joint = jnp.zeros_like(bea_joint)
            for i in reversed(range(n)):
                co_joint = jnp.where(outside[i], i, co_joint)
            joint = jnp.where(p.algorithm == _BEA, bea_joint, co_joint)

            # Error statistics over the measured samples 0..j* (the violating sample
            # is measured too, so a cut BEA trial reports ||e|| >= eps, as in Fig. 3).
            measured = alive & ~diverged
            max_abs = [jnp.where(measured, jnp.maximum(c["max_abs"][i], abs_e[i]), c["max_abs"][i])
                       for i in range(n)]
            norm_max = jnp.where(measured, jnp.maximum(c["norm_max"], norm_e), c["norm_max"])

            q_rec = [jnp.where(measured, q[i], c["q_rec"][i]) for i in range(n)]
            stopped = cut | diverged
            j_star = jnp.where(stopped, j, c["j_star"])
            stop_joint = jnp.where(cut, joint, c["stop_joint"])
            alive = alive & ~stopped
            still = c["alive"] & ~stopped

            # Learning update (3.2) with L = Ahat, only for samples j < j*.
            Lv_ed = _mat(p.Lv, ed, st.diagonal_gains)
            Lp_e = _mat(p.Lp, e, st.diagonal_gains)
            learn = _mat(Ahat, [qdd_d[i] - qdd[i] + Lv_ed[i] + Lp_e[i] for i in range(n)])
            u_next = tuple(jnp.where(alive, u_j[i] + learn[i], u_j[i]) for i in range(n))

            # Integrate to t_{j+1} (zero-order hold of u_k(t_j)); frozen after j*.
            q_new, qd_new = rk4(p, u_j, sig, q, qd, qdd, t)
            c = dict(
                q=[jnp.where(alive, q_new[i], q[i]) for i in range(n)],
                qd=[jnp.where(alive, qd_new[i], qd[i]) for i in range(n)],
                alive=still, j_star=j_star, stop_joint=stop_joint,
                max_abs=max_abs, norm_max=norm_max, diverged=c["diverged"] | diverged,
                q_rec=q_rec,
            )
            out = (u_next, tuple(q_rec)) if record else (u_next, None)
            if st.tie:  # everything the sample emits, in one fusion
                c, out = la.tie((c, out))
            return pack(c), out

        # Masked early termination: the scan runs chunk by chunk inside a while loop
        # that stops once no run is alive (every run cut, diverged or inactive).
        # Samples never reached keep u_k (no learning at or after j*, SPEC 3).
        C = st.chunk

        def more(state):
            k, c, _, _ = state
            return (k < st.samples // C) & jnp.any(unpack(c)["alive"])

        def chunk(state):
            k, c, u_next, traj = state
            start = k * C
            js = start + jnp.arange(C, dtype=jnp.int32)
            u_c = tuple(jax.lax.dynamic_slice_in_dim(x, start, C) for x in u)
            c, (u_c, q_c) = jax.lax.scan(body, c, (js, u_c))
            if learn:
                u_next = tuple(jax.lax.dynamic_update_slice_in_dim(x, y, start, 0) for x, y in zip(u_next, u_c))
            if record:
                traj = tuple(jax.lax.dynamic_update_slice_in_dim(x, y, start, 0) for x, y in zip(traj, q_c))
            return k + 1, c, u_next, traj

        traj0 = tuple(jnp.zeros_like(x) for x in u) if record else None
        k_end, c, u_next, q_traj = jax.lax.while_loop(
            more, chunk, (jnp.asarray(0, jnp.int32), pack(init), tuple(jnp.copy(x) for x in u) if learn else None,
                          traj0))
        if not learn:
            u_next = u
        c = unpack(c)
        if record:  # after the last chunk run, the recorded position stays frozen
            rows = jnp.arange(st.samples)[:, None]
            q_traj = tuple(jnp.where(rows >= k_end * C, c["q_rec"][i], q_traj[i]) for i in range(n))
        stats = _TrialStats(
            j_star=c["j_star"], stop_joint=c["stop_joint"],
            max_abs_error=jnp.stack(c["max_abs"]), error_norm_max=c["norm_max"],
            diverged=c["diverged"],
        )
        return u_next, stats, q_traj

    return trial


_TRACES = {"iteration": 0}


def trace_count() -> int:
    """How many times the batched ILC iteration has been traced (compiled)."""
    return _TRACES["iteration"]


@functools.partial(jax.jit, static_argnames=("st", "record", "learn"), donate_argnames=("u",))
def _iteration(st: _Static, p: _Params, u, active, last, record=False, learn=True):
    """Trial k and update for the whole batch; runs that finish keep their u_k.

    ``learn=False`` only measures the trial (the returned u is u_k).
    """
    _TRACES["iteration"] += 1
    u_next, stats, q_traj = _make_trial(st)(p, u, active, record, learn)
    n = st.n
    full = stats.j_star == st.N + 1
    goal = active & full & ~stats.diverged
    for i in range(n):
        goal = goal & (stats.max_abs_error[i] < p.mu)
    keep = goal | stats.diverged | ~active | last  # the feed-forward of the last trial
    u_out = tuple(jnp.where(keep, u[i], u_next[i]) for i in range(n))
    return u_out, stats, goal, q_traj


@dataclasses.dataclass(frozen=True)
class IlcResult:
    """Results of a batch of ILC runs as NumPy arrays (B runs, K trials at most, n joints).

    Per-iteration arrays have K = the largest number of trials any run made; entries
    past a run's own ``trials`` are padding: NaN for floats, -1 for integers, False
    for flags. ``iterations[b]`` is the index k of run b's last trial: the trial that
    met the goal when ``converged[b]``.
    """

    algorithm: tuple  # (B,) str
    iterations: np.ndarray  # (B,) int
    trials: np.ndarray  # (B,) int, = iterations + 1
    converged: np.ndarray  # (B,) bool
    diverged: np.ndarray  # (B,) bool
    stop_time: np.ndarray  # (B, K) T_k [s]
    cut: np.ndarray  # (B, K) bool, trial stopped by the constraint
    stop_joint: np.ndarray  # (B, K) int, joint that cut the trial (0-based), -1 if none
    max_abs_error: np.ndarray  # (B, K, n) max_j |e_i(t_j)| over the measured samples
    error_norm_max: np.ndarray  # (B, K) max_j ||e(t_j)||_2 over the measured samples
    u: np.ndarray  # (B, N+1, n) feed-forward of each run's last trial
    q: np.ndarray  # (B, N+1, n) sampled positions of the last trial (frozen after j*)
    t: np.ndarray  # (N+1,) sample times
    traj: np.ndarray | None  # (B, K, M, n) positions of every trial at traj_t, if saved
    traj_t: np.ndarray | None  # (M,)
    gains: Gains  # (B, n, n) each
    eps: np.ndarray  # (B,)
    mu: np.ndarray  # (B,)
    q_min: np.ndarray  # (B, n)
    q_max: np.ndarray  # (B, n)
    disturbance_scale: np.ndarray  # (B,)
    dt: float  # effective sample step T / N
    substeps: int
    wall_time: float  # seconds spent in run_ilc

    @property
    def batch(self) -> int:
        return len(self.algorithm)

    @property
    def cut_trials(self) -> np.ndarray:
        """(B,) number of cut trials of each run."""
        return self.cut.sum(axis=1)

    @property
    def final_max_abs_error(self) -> np.ndarray:
        """(B, n) max |e_i| of each run's last trial."""
        return self.max_abs_error[np.arange(self.batch), self.iterations]

    def table(self) -> list:
        """One dict per run with plain Python values (for printing or a DataFrame)."""
        rows = []
        for b in range(self.batch):
            rows.append(dict(
                run=b, algorithm=self.algorithm[b], converged=bool(self.converged[b]),
                diverged=bool(self.diverged[b]), iterations=int(self.iterations[b]),
                cut_trials=int(self.cut_trials[b]),
                final_max_abs_error=[float(x) for x in self.final_max_abs_error[b]],
            ))
        return rows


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


def _same_kinematics(robot: Robot, estimate: Robot) -> bool:
    return all(
        np.array_equal(np.asarray(getattr(robot, f)), np.asarray(getattr(estimate, f)))
        for f in ("axes", "links", "coms")
    )


def _nested(m: np.ndarray, dtype="float64") -> tuple:
    """(B, n, n) -> n x n nested tuple of (B,) arrays."""
    return tuple(tuple(jnp.asarray(m[:, i, j], dtype) for j in range(m.shape[2])) for i in range(m.shape[1]))


@dataclasses.dataclass(frozen=True)
class Batch:
    """A validated batch, ready for the jitted iteration: static part and array leaves."""

    st: _Static
    p: _Params
    algorithms: tuple
    gains: Gains  # (B, n, n) each
    eps: np.ndarray
    mu: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    disturbance_scale: np.ndarray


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
    dtype: str = "float64",
) -> Batch:
    """Validate the arguments of :func:`run_ilc` and build the batch (see there)."""
    if dtype not in DTYPES:
        raise ValueError(f"dtype: must be one of {list(DTYPES)}, got {dtype!r}")
    validate_robot(robot, "robot")
    validate_robot(estimate, "estimate")
    n = robot.n
    if estimate.n != n:
        raise ValueError(f"estimate: has {estimate.n} joints, robot has {n}")
    algos = [algorithm] if isinstance(algorithm, str) else list(algorithm)
    for a in algos:
        if a not in ALGORITHMS:
            raise ValueError(f"algorithm: unknown name {a!r}; expected one of {list(ALGORITHMS)}")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ValueError(f"substeps: must be an integer >= 1, got {substeps!r}")
    if not (np.isfinite(dt) and 0 < dt <= T):
        raise ValueError(f"dt: must be in (0, T={T:g}], got {dt!r}")

    mats = _gain_matrices(gains, n)
    B = _batch_size(
        *(m.shape[0] for m in mats), len(algos),
        _leading(eps, 0), _leading(mu, 0), _leading(disturbance_scale, 0),
        *([] if bounds is None else [_leading(bounds[0], 1), _leading(bounds[1], 1)]),
    )
    mats = [np.broadcast_to(m, (B, n, n)).copy() for m in mats]
    if len(algos) == 1:
        algos = algos * B
    eps_b = _per_run(eps, B, "eps")
    mu_b = _per_run(mu, B, "mu")
    scale_b = _per_run(disturbance_scale, B, "disturbance_scale")
    guard_b = _per_run(divergence_guard, B, "divergence_guard")
    for name, values in (("eps", eps_b), ("mu", mu_b), ("divergence_guard", guard_b)):
        bad = ~(np.isfinite(values) & (values > 0))
        if bad.any():
            raise ValueError(f"{name}: must be finite and > 0, got {values[bad][0]!r}")
    if not np.all(np.isfinite(scale_b)):
        raise ValueError(f"disturbance_scale: must be finite, got {scale_b[~np.isfinite(scale_b)][0]!r}")
    for field, m in zip(Gains._fields, mats):
        bad = ~np.isfinite(m) | (m < 0)
        if bad.any():
            raise ValueError(f"gains.{field}: entries must be finite and >= 0, got {m[bad][0]!r}")
    if bounds is None:  # one evaluation of the reference for the whole batch
        q_min, q_max = default_bounds(eps_b, T, reference=reference)
    else:
        q_min = _per_run(bounds[0], B, "bounds.q_min", (n,))
        q_max = _per_run(bounds[1], B, "bounds.q_max", (n,))
        if np.any(q_min >= q_max):
            raise ValueError(f"bounds: need q_min < q_max, got q_min={q_min.tolist()}, q_max={q_max.tolist()}")
        q0 = np.asarray(reference(np.float64(0.0))[0])
        outside = np.any((q0 <= q_min) | (q0 >= q_max), axis=-1) & (np.asarray(algos) == "co")
        if outside.any():
            b = int(np.flatnonzero(outside)[0])
            raise ValueError(f"bounds: q_d(0)={q0.tolist()} is outside the CO box of run {b}: "
                             f"[{q_min[b].tolist()}, {q_max[b].tolist()}]")

    N = int(round(T / dt))
    st = _Static(
        n=n, N=N, dt_eff=T / N, substeps=int(substeps),
        shared_kinematics=_same_kinematics(robot, estimate),
        diagonal_gains=all(np.array_equal(m, m * np.eye(n)) for m in mats),
        tie=True, dtype=dtype, chunk=min(SMALL_CHUNK if B <= SMALL_BATCH else CHUNK, N + 1),
        robot=_Frozen(robot), estimate=_Frozen(estimate),
        reference=reference, disturbance=disturbance,
    )
    f = lambda x: jnp.asarray(x, dtype)
    p = _Params(
        Kp=_nested(mats[0], dtype), Kv=_nested(mats[1], dtype), Lp=_nested(mats[2], dtype),
        Lv=_nested(mats[3], dtype),
        algorithm=jnp.asarray([ALGORITHMS.index(a) for a in algos], jnp.int32),
        eps=f(eps_b), mu=f(mu_b),
        q_min=tuple(f(q_min[:, i]) for i in range(n)),
        q_max=tuple(f(q_max[:, i]) for i in range(n)),
        disturbance_scale=f(scale_b), guard=f(guard_b),
    )

    return Batch(st=st, p=p, algorithms=tuple(algos), gains=Gains(*mats), eps=eps_b, mu=mu_b,
                 q_min=q_min, q_max=q_max, disturbance_scale=scale_b)


_STATE_SHAPES = {
    "u": lambda B, N, n, K, M: (N + 1, B, n), "active": lambda B, N, n, K, M: (B,),
    "stop_time": lambda B, N, n, K, M: (B, K), "cut": lambda B, N, n, K, M: (B, K),
    "stop_joint": lambda B, N, n, K, M: (B, K), "max_abs_error": lambda B, N, n, K, M: (B, K, n),
    "error_norm_max": lambda B, N, n, K, M: (B, K), "iterations": lambda B, N, n, K, M: (B,),
    "converged": lambda B, N, n, K, M: (B,), "diverged": lambda B, N, n, K, M: (B,),
}  # with saved trajectories also "q_last" (B, N+1, n) and "traj" (B, K, M, n)


def _restore(state: dict, B, N, n, K, traj_idx) -> dict:
    """Copy a checkpointed loop state, checking it fits this run."""
    M = 0 if traj_idx is None else len(traj_idx)
    out = {"next_k": int(np.asarray(state["next_k"]))}
    for key, shape in _STATE_SHAPES.items():
        value = np.array(state[key])
        if value.shape != shape(B, N, n, K, M):
            raise ValueError(f"resume_from.{key}: shape {value.shape} does not fit this run "
                             f"(expected {shape(B, N, n, K, M)}); the checkpoint is of another config")
        out[key] = value
    if M:
        for key, shape in (("q_last", (B, N + 1, n)), ("traj", (B, K, M, n))):
            if key not in state or np.shape(state[key]) != shape:
                raise ValueError(f"resume_from.{key}: missing or of another shape; "
                                 "the checkpoint is of another config")
            out[key] = np.array(state[key])
    return out


def memory_estimate(B: int, N: int, n: int, K: int, M: int = 0) -> int:
    """Bytes a run of B runs on N+1 samples needs at its peak (float64), roughly.

    The feed-forward lives on the sample grid: u_k and u_{k+1} are (N+1, B, n) each
    on device during a trial; at the end the results' u and q are on the host while
    u and the recorded positions are on device (four grids; measured at B = 4096,
    dt = 1e-3: 2.8 GB with 0.6 GB per grid). Histories are (B, K, n); saved
    trajectories (B, K, M, n) and the last trial's positions on the host.
    """
    grid = 8 * (N + 1) * B * n
    return 4 * grid + 8 * B * K * (2 * n + 4) + (8 * B * K * M * n + grid if M else 0)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where it cannot be read)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def check_memory(B: int, N: int, n: int, K: int, M: int = 0) -> None:
    """Raise ValueError when the run would not fit in the available memory."""
    need, have = memory_estimate(B, N, n, K, M), available_memory()
    if have is not None and need > have:
        raise ValueError(
            f"batch: {B} runs x {N + 1} samples need about {need / 2**30:.1f} GiB of memory, "
            f"{have / 2**30:.1f} GiB are available (use fewer runs, a larger dt, or fewer saved trajectories)"
        )


def run_ilc(
    robot: Robot,
    estimate: Robot,
    gains: Gains,
    algorithm: str | Sequence[str],
    *,
    dt: float = 1e-3,
    substeps: int = 1,
    max_iterations: int = 100,
    eps=0.3,
    mu=0.005,
    bounds=None,
    disturbance_scale=1.0,
    T: float = 2.0 * math.pi,
    divergence_guard=1e4,
    save_trajectories: int = 0,
    progress: Callable | None = None,
    checkpoint: Callable | None = None,
    resume_from: dict | None = None,
    devices: int | None = None,
    reference: Callable = paper_desired,
    disturbance: Callable = paper_disturbance,
    dtype: str = "float64",
) -> IlcResult:
    """Run a batch of ILC runs (BEA, CO or unconstrained) until each meets the goal.

    Args:
      robot: the true robot (A, n).
      estimate: the estimated robot (Ahat: the feedback (3.1) and L of (3.2)).
      gains: :class:`Gains`; any field may carry a leading batch axis.
      algorithm: "bea", "co" or "ilc", or a sequence of them (one per run).
      dt: sample step; N = round(T / dt), the effective step is T / N.
      substeps: RK4 steps per sample interval.
      max_iterations: the most trials per run.
      eps: BEA radius, scalar or (B,).
      mu: accuracy goal on max_j |e_i(t_j)|, scalar or (B,).
      bounds: CO box (Q_min, Q_max), each (n,) or (B, n); default SPEC's box for
        each run's eps.
      disturbance_scale: factor on eta of (3.7), scalar or (B,).
      T: trial duration [s].
      divergence_guard: a run whose |q_i| or |q'_i| exceeds this (or turns
        non-finite) is stopped and reported diverged.
      save_trajectories: if > 0, keep every trial's sampled positions every this
        many samples (``IlcResult.traj``, for figures of the learning); 0 keeps the
        last trial's only.
      progress: optional ``callback(k, info)`` after every iteration, with ``info`` a
        dict of plain values (``finished``, ``total``, ``worst_error``).
      checkpoint: optional ``callback(state)`` after every iteration, with ``state``
        a dict of NumPy arrays (the loop state: ``next_k``, ``u``, ``active`` and the
        histories so far); saving it lets an interrupted run resume.
      resume_from: such a state; the run continues at iteration ``next_k`` and
        ends with exactly the results of an uninterrupted run.
      devices: how many devices the batch axis is sharded over; default all of
        them for batches of at least ``jilc.parallel.SHARD_BATCH`` runs, else one.
      reference, disturbance: functions of time returning (q_d, q'_d, q''_d) and eta,
        each of shape (..., n).
      dtype: "float64" (default) or "float32", the precision of the simulation and
        of u on device (robot constants fold into the code in that precision;
        results come back as float64 arrays).

    Returns:
      :class:`IlcResult`.
    """
    import time

    start = time.perf_counter()
    if not (isinstance(max_iterations, (int, np.integer)) and max_iterations >= 1):
        raise ValueError(f"max_iterations: must be an integer >= 1, got {max_iterations!r}")
    batch = prepare(robot, estimate, gains, algorithm, dt=dt, substeps=substeps, eps=eps, mu=mu,
                    bounds=bounds, disturbance_scale=disturbance_scale, T=T,
                    divergence_guard=divergence_guard, reference=reference, disturbance=disturbance,
                    dtype=dtype)
    st, algos = batch.st, list(batch.algorithms)
    n, N, B = st.n, st.N, len(algos)
    place = Placement(B, choose_devices(B, devices))
    p = place.put_tree(batch.p)

    K = int(max_iterations)
    every = int(save_trajectories)
    if every < 0:
        raise ValueError(f"save_trajectories: must be >= 0, got {save_trajectories!r}")
    traj_idx = np.arange(0, N + 1, every) if every else None
    check_memory(B, N, n, K, 0 if traj_idx is None else len(traj_idx))

    if resume_from is not None:
        s = _restore(resume_from, B, N, n, K, traj_idx)
    else:
        s = dict(
            next_k=0,
            u=None,  # (3.4): u_0 = 0, made on device below; the host copy only for checkpoints
            active=np.ones((B,), bool),
            stop_time=np.full((B, K), np.nan), cut=np.zeros((B, K), bool),
            stop_joint=np.full((B, K), -1, np.int64), max_abs_error=np.full((B, K, n), np.nan),
            error_norm_max=np.full((B, K), np.nan), iterations=np.full((B,), -1, np.int64),
            converged=np.zeros((B,), bool), diverged=np.zeros((B,), bool),
        )
        if every:
            s["q_last"] = np.zeros((B, N + 1, n))
            s["traj"] = np.full((B, K, len(traj_idx), n), np.nan)
    active = s["active"]
    if s["u"] is None:
        u = tuple(place.zeros((st.samples, B), st.dtype) for _ in range(n))
    else:
        u = tuple(place.put(x, fill=0.0) for x in pad_samples(st, [s["u"][:, :, i] for i in range(n)]))
    def runs_first(xs) -> np.ndarray:
        """n device arrays (samples, B) -> one host array (B, N+1, n), a joint at a time."""
        out = np.empty((B, N + 1, n))
        for i, x in enumerate(xs):
            out[:, :, i] = place.take(x)[: N + 1].T
        return out

    for k in range(s["next_k"], K):
        if not active.any():
            break
        last = k == K - 1
        u, stats, goal, q_k = _iteration(st, p, u, place.put(active, fill=False), last,
                                         record=bool(every))
        stats = jax.tree_util.tree_map(place.take, stats)
        j_star = stats.j_star
        idx = np.flatnonzero(active)
        s["stop_time"][idx, k] = np.where(j_star[idx] <= N, j_star[idx] * st.dt_eff, T)
        div = np.asarray(stats.diverged)
        s["cut"][idx, k] = (j_star[idx] <= N) & ~div[idx]
        s["stop_joint"][idx, k] = np.asarray(stats.stop_joint)[idx]
        s["max_abs_error"][idx, k] = np.asarray(stats.max_abs_error).T[idx]
        s["error_norm_max"][idx, k] = np.asarray(stats.error_norm_max)[idx]
        if every:
            q_k = runs_first(q_k)
            s["q_last"][idx] = q_k[idx]
            s["traj"][idx, k] = q_k[idx][:, traj_idx]
        goal = place.take(goal)
        s["iterations"][idx] = k
        s["converged"] |= goal
        s["diverged"] |= div & active
        active = active & ~goal & ~div
        s["active"], s["next_k"] = active, k + 1
        if progress is not None:
            progress(k, dict(finished=int(B - active.sum()), total=B,
                             worst_error=float(np.nanmax(s["error_norm_max"][:, k])) if idx.size else 0.0))
        if checkpoint is not None:
            s["u"] = np.stack([np.asarray(place.take(x)[: N + 1], np.float64) for x in u], axis=-1)
            checkpoint(s)
    stop_time, cut, stop_joint = s["stop_time"], s["cut"], s["stop_joint"]
    max_abs, norm_max, iterations = s["max_abs_error"], s["error_norm_max"], s["iterations"]
    converged, diverged, q_last, traj = s["converged"], s["diverged"], s.get("q_last"), s.get("traj")
    K_run = int(iterations.max()) + 1

    u_final = runs_first(u)
    if not every:
        # The trajectory of each run's last trial: rerun it once with its final u,
        # measuring only (u is donated to it; its host copy is above).
        everyone = place.put(np.ones((B,), bool), fill=False)
        _, _, _, q_traj = _iteration(st, p, u, everyone, True, record=True, learn=False)
        del u
        q_last = runs_first(q_traj)
        del q_traj

    return IlcResult(
        algorithm=tuple(algos),
        iterations=iterations, trials=iterations + 1,
        converged=converged, diverged=diverged,
        stop_time=stop_time[:, :K_run], cut=cut[:, :K_run], stop_joint=stop_joint[:, :K_run],
        max_abs_error=max_abs[:, :K_run], error_norm_max=norm_max[:, :K_run],
        u=u_final,
        q=q_last,
        t=np.arange(N + 1) * st.dt_eff,
        traj=None if traj is None else traj[:, :K_run],
        traj_t=None if traj_idx is None else traj_idx * st.dt_eff,
        gains=batch.gains, eps=batch.eps, mu=batch.mu, q_min=batch.q_min, q_max=batch.q_max,
        disturbance_scale=batch.disturbance_scale, dt=st.dt_eff, substeps=int(substeps),
        wall_time=time.perf_counter() - start,
    )
