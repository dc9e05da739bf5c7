"""Convergence certificates of a batch of runs: the trial linearised along the
reference, matrix-free (docs/laws.md#certificates).

Linearised along the reference, one ILC iteration maps an input deviation
du_k = u_k - u* to du_{k+1} = M du_k with

    M = Q (I - L G),

G = dy/du the lifted input-to-output map of the trial at u* (the feed-forward under
which the undisturbed closed loop follows q_d: A(q_d) (q''_d - q''(0)) at each
sample, from the closed loop's own stage), L the law's lifted learning operator
and Q the Q filter (I without one). For a per-sample law (model-based (3.2), PD,
a registered one) M v is the forward-mode product of the smooth trial's u_{k+1}
map (:mod:`jilc.engine.smooth`, no stop); for a trial-level law it is
v + L(-G v) (gradient: I - beta G^T G; norm-optimal: I - (w_q G^T G + w_r)^-1 w_q G^T G,
both symmetric). The certificates per run:

* ``sigma``: the largest singular value of M, by Lanczos on M^T M with full
  reorthogonalisation (``iterations`` steps; M^T by ``jax.linear_transpose``);
  sigma < 1: ||u_k - u*||_2 decreases at every iteration of the linearised trial
  (monotonic convergence);
* ``rho``: the spectral radius of M (asymptotic convergence iff < 1). Without a Q
  filter, M of a per-sample law is block lower triangular (causality: u_j acts on
  the samples after j, and on step_j through q''_j only), so its eigenvalues are
  those of its n x n diagonal blocks d u_{k+1}(t_j) / d u_k(t_j) at the states of u*'s
  trial ("blocks", exact; the last sample's input u_N acts on no measured sample
  and is left out of every certificate);
  a trial-level law's M is symmetric, so rho = sigma ("symmetric"); with a Q filter
  rho is the power iteration's growth rate of M ("power", an estimate);
* ``rho_24``: the paper's sufficient condition (2.4) evaluated along q_d:
  max_j ||I - Ahat(q_d(t_j)) A(q_d(t_j))^-1||_2 (the diagonal block of (3.2)'s M).

Every run of the batch (gain sets, laws, model variants) is certified in one
compiled call; the stop rules and the disturbance play no part.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .batch import prepare
from .closed_loop import models, stage
from .components import laws as laws_
from .components import q_filter
from .components.conjugate_gradient import dot
from .components.laws import Linearised, ModelBasedLaw
from .components.stop_rules import NoStop
from .linearised import output_map
from .options import RunOptions
from .signals import signals
from .smooth import smooth_trial

__all__ = ["Certificate", "certify", "reference_input", "iteration_map"]

_SHARP = 1e-6  # the smooth trial's stop width: with no stop rule every weight is exactly 1


class Certificate(NamedTuple):
    """Per-run convergence certificates (see the module doc), each (B,)."""

    rho: np.ndarray  # spectral radius of M (asymptotic: < 1)
    sigma: np.ndarray  # largest singular value of M (monotonic in ||u - u*||_2: < 1)
    rho_24: np.ndarray  # (2.4) along q_d: max_j ||I - Ahat A^-1||_2
    rho_method: tuple  # per run: "blocks", "symmetric" or "power"
    laws: tuple  # per run: its law's name
    u_star: np.ndarray  # (B, N + 1, n) the feed-forward the trial is linearised at

    @property
    def monotonic(self) -> np.ndarray:
        return self.sigma < 1.0

    @property
    def asymptotic(self) -> np.ndarray:
        return self.rho < 1.0


def _nominal(st, p):
    """(st, p) without stop rules and without the disturbance."""
    st = dataclasses.replace(st, stop_rules=(NoStop(),))
    d = p.plant.disturbance
    p = p._replace(plant=p.plant._replace(disturbance=d._replace(scale=jnp.zeros_like(d.scale))),
                   stop=p.stop._replace(rule=jnp.zeros_like(p.stop.rule)))
    return st, p


def _at_sample(st, p, j, state=None):
    """(sig, q, q' as (B,) lists) at sample j: the reference's, or ``state`` (q_j, q'_j)."""
    B = p.law.law.shape[0]
    sig = signals(st, j.astype(st.dtype) * st.dt_eff)
    q, qd = (sig[0], sig[1]) if state is None else state
    return sig, [jnp.broadcast_to(x, (B,)) for x in q], [jnp.broadcast_to(x, (B,)) for x in qd]


def _jacobian(f, u):
    """(B, n, n) d f / d u of f: n (B,) -> n (B,), by n forward products."""
    cols = [jax.jvp(f, (u,), ([jnp.where(i == c, 1.0, 0.0) * jnp.ones_like(u[0]) for i in range(len(u))],))[1]
            for c in range(len(u))]
    return jnp.stack([jnp.stack(col, -1) for col in cols], -1)  # [b, row, col]


def reference_input(st, p) -> tuple:
    """u* on the grid (n arrays (N + 1, B)): the feed-forward under which the closed loop
    at x_d(t_j) has q''(t_j) = q''_d(t_j) (the closed loop's q'' is affine in u_j)."""
    m = models(st, p)

    def one(j):
        sig, q, qd = _at_sample(st, p, j)
        qdd = lambda u: stage(st, p, m, u, sig, q, qd).qdd  # noqa: E731
        zero = [jnp.zeros_like(x) for x in q]
        Ainv = _jacobian(qdd, zero)
        gap = jnp.stack([sig[2][i] - qdd(zero)[i] for i in range(st.n)], -1)  # (B, n)
        return jnp.linalg.solve(Ainv, gap[..., None])[..., 0]  # (B, n)

    u = jax.vmap(one)(jnp.arange(st.N + 1, dtype=jnp.int32))  # (N + 1, B, n)
    return tuple(u[..., i] for i in range(st.n))


def _blocks(st, p, u_star, law_of, states=None):
    """(N + 1, B, n, n) the diagonal blocks d u_{k+1}(t_j) / d u_k(t_j) of ``law_of(x)`` (the law's
    step at the stage x) at the states (q_j, q'_j) of ``states`` (n arrays (N + 1, B) each), default
    the reference's."""
    m = models(st, p)

    def one(j, u_j, state):
        sig, q, qd = _at_sample(st, p, j, state)
        f = lambda u: [u[i] + s for i, s in enumerate(law_of(stage(st, p, m, u, sig, q, qd, keep_Ahat=True)))]  # noqa: E731
        return _jacobian(f, list(u_j))

    return jax.vmap(one)(jnp.arange(st.N + 1, dtype=jnp.int32), tuple(u_star), states)


def iteration_map(st, p, u_star) -> tuple:
    """(M, M^T): v -> M v and w -> M^T w on n arrays (N + 1, B) (the module doc)."""
    n1 = st.N + 1
    _, next_jvp = jax.linearize(lambda u: smooth_trial(st, p, u, _SHARP).u_next, u_star)
    next_t = jax.linear_transpose(next_jvp, u_star)
    G = None
    if laws_.trial_level(st.laws):
        _, G = jax.linearize(output_map(st, p), u_star)
        GT = jax.linear_transpose(G, u_star)
        ones = jnp.ones((n1, u_star[0].shape[-1]), bool)
        lin = lambda w: Linearised(e=tuple(-x for x in G(w)), mask=ones, jvp=G, vjp=lambda z: GT(tuple(z))[0])  # noqa: E731

    def trial_part(v, out):
        return out if G is None else laws_.trial_update(st.laws, p.law, out, lin(v))

    def M(v):
        return trial_part(v, next_jvp(tuple(v)))

    def MT(w):
        return trial_part(w, next_t(tuple(w))[0])  # the trial-level part is symmetric

    if not st.q_order:
        return M, MT
    Qf = lambda v: q_filter.apply(st.q_order, p.law.q, tuple(v), st.N)  # noqa: E731
    QT = jax.linear_transpose(Qf, u_star)
    return (lambda v: Qf(M(v))), (lambda w: MT(QT(tuple(w))[0]))


def _normalised(v):
    norm = jnp.sqrt(dot(v, v))
    return tuple(x / norm for x in v), norm


def _lanczos_max(A, v0, K: int):
    """(B,) the largest eigenvalue of the symmetric PSD ``A`` (per run) by K Lanczos steps
    with full reorthogonalisation (the largest Ritz value of the tridiagonal matrix)."""
    flat = lambda v: jnp.stack(v)  # noqa: E731  (n, N + 1, B)
    B = v0[0].shape[-1]
    V = jnp.zeros((K,) + flat(v0).shape, v0[0].dtype)
    v = flat(_normalised(v0)[0])

    def step(k, state):
        V, v, v_prev, beta_prev, alphas, betas = state
        V = V.at[k].set(v)
        w = flat(A(tuple(v))) - beta_prev * v_prev
        alpha = jnp.sum(w * v, axis=(0, 1))
        w = w - alpha * v
        w = w - jnp.einsum("kb,kijb->ijb", jnp.einsum("kijb,ijb->kb", V, w), V)  # reorthogonalise
        beta = jnp.sqrt(jnp.sum(w * w, axis=(0, 1)))
        ok = beta > 1e-13 * jnp.maximum(jnp.abs(alpha), 1.0)  # an invariant subspace: stop adding to it
        v_new = jnp.where(ok, w / jnp.where(ok, beta, 1.0), 0.0)
        return V, v_new, v, jnp.where(ok, beta, 0.0), alphas.at[k].set(alpha), betas.at[k].set(jnp.where(ok, beta, 0.0))

    zeros = jnp.zeros((K, B), v.dtype)
    _, _, _, _, alphas, betas = jax.lax.fori_loop(0, K, step, (V, v, jnp.zeros_like(v), jnp.zeros((B,), v.dtype),
                                                               zeros, zeros))
    T = jax.vmap(lambda a, b: jnp.diag(a) + jnp.diag(b[:-1], 1) + jnp.diag(b[:-1], -1), in_axes=1)(alphas, betas)
    return jnp.linalg.eigvalsh(T)[:, -1]


@functools.partial(jax.jit, static_argnames=("st", "iterations"))
def _certify(st, p, key, iterations: int):
    st, p = _nominal(st, p)
    u_star = reference_input(st, p)
    M0, MT0 = iteration_map(st, p, u_star)
    acting = (jnp.arange(st.N + 1) < st.N)[:, None]  # u_N acts on no measured sample: projected out
    P = lambda v: tuple(jnp.where(acting, x, 0.0) for x in v)  # noqa: E731
    M = lambda v: P(M0(P(v)))  # noqa: E731
    MT = lambda w: P(MT0(P(w)))  # noqa: E731
    v0 = P(tuple(jax.random.normal(k, u_star[0].shape, st.dtype) for k in jax.random.split(key, st.n)))
    K = min(iterations, st.N * st.n)
    sigma = jnp.sqrt(jnp.maximum(_lanczos_max(lambda v: MT(M(v)), v0, K), 0.0))

    def power(k, state):  # power iteration on M: the mean log growth over the second half
        v, log_sum = state
        v, norm = _normalised(M(v))
        return v, log_sum + jnp.where(k >= iterations // 2, jnp.log(norm), 0.0)

    rho_power = jnp.exp(jax.lax.fori_loop(0, iterations, power, (_normalised(v0)[0], jnp.zeros_like(sigma)))[1]
                        / (iterations - iterations // 2)) if st.q_order else sigma
    spectral = lambda D: jnp.max(jnp.abs(jnp.linalg.eigvals(D[:-1])), axis=(0, -1))  # noqa: E731  j < N
    per_sample = [law for law in st.laws if not law.trial_level]
    trial = smooth_trial(st, p, u_star, _SHARP, record=True)  # the trial of u* (y = q: no disturbance)
    rho_blocks = spectral(_blocks(st, p, u_star, lambda x: laws_.step(st.laws, p.law, x), (trial.y, trial.yd))
                          ) if per_sample else sigma
    mb = _blocks(st, p, u_star, lambda x: ModelBasedLaw().step(p.law, x))
    rho_24 = jnp.max(jnp.linalg.norm(mb, ord=2, axis=(-2, -1)), axis=0)
    return rho_blocks, rho_power, sigma, rho_24, jnp.stack(u_star, -1)


def certify(robot, estimate, gains, law="model_based", *, iterations: int = 200, seed: int = 0,
            **options) -> Certificate:
    """Convergence certificates of each run of a batch (see the module doc).

    Args:
      robot, estimate, gains: as for :func:`jilc.run_ilc` (any may be batched).
      law: the learning law, one name or one per run (as ``run_ilc``'s ``law``).
      iterations: Lanczos and power-iteration steps (sigma is a lower bound that
        grows to the largest singular value with them; exact once they reach the
        N n inputs).
      seed: the power iteration's random start.
      **options: ``run_ilc``'s batch options (dt, T, gamma_p, gamma_d, q_cutoff,
        q_order, beta, weight_q, weight_r, cg_tol, cg_maxiter, law_params,
        reference, ...).

    Returns:
      :class:`Certificate`.
    """
    if isinstance(iterations, bool) or not (isinstance(iterations, int) and iterations >= 2):
        raise ValueError(f"iterations: must be an integer >= 2, got {iterations!r}")
    batch_keys = {k for k, v in RunOptions.__dataclass_fields__.items() if v.metadata["batch"]}
    for key in options:
        if key not in batch_keys:
            raise TypeError(f"certify() got an unexpected keyword argument {key!r}")
    with jax.enable_x64(True):
        batch = prepare(robot, estimate, gains, "ilc", law=law, **options)
        st, p = batch.st, batch.p
        rho_blocks, rho_power, sigma, rho_24, u_star = (np.asarray(x, np.float64) for x in _certify(
            st, p, jax.random.PRNGKey(seed), iterations))
    codes = np.asarray(p.law.law)
    filtered = np.zeros(len(codes), bool) if p.law.q is None else np.asarray(p.law.q.on)
    method = tuple("power" if f else "symmetric" if st.laws[c].trial_level else "blocks"
                   for c, f in zip(codes, filtered))
    rho = np.select([np.asarray(method) == "power", np.asarray(method) == "symmetric"], [rho_power, sigma],
                    rho_blocks)
    return Certificate(rho=rho, sigma=sigma, rho_24=rho_24, rho_method=method, laws=batch.laws,
                       u_star=np.moveaxis(u_star, 1, 0))
