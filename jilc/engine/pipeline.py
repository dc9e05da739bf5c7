"""Pipelined ILC iterations: P consecutive trials of a small batch in one scan.

Trial k + 1 needs u_{k+1}(t_j) only at sample j, and the learning update (3.2)
writes u_{k+1}(t_j) at sample j of trial k. So trial k + 1 can run one sample
behind trial k, trial k + 2 two samples behind, and so on: at scan step s the
pipeline's trial p (= trial k + p) is at sample j = s - p, and takes as its u(t_j)
what trial p - 1 emitted one step earlier. The P trials then form one batch of
P x B runs (trial-major), which the kernels of a sample process at the cost of
about one: a batch of one run is bound by the number of kernels per sample, not
by their arithmetic (README, "Where the time goes").

Each trial computes exactly what it computes alone, so the results are those of P
calls of the single trial. A run that meets its goal (or diverges, or reaches
max_iterations) at trial p has computed trials p + 1 .. P - 1 in vain; the loop
discards them. The trial-stopping rule is unchanged: a cut trial freezes at j*,
and its successors still receive u(t_j) for j >= j* (= the cut trial's own, (3.2)
learns nothing there).

Each step also emits the trials' recorded positions with their u_{k+1}(t_j) (one
write), so a run whose last trial is in the call has that trial's positions: the
loop then needs no measuring rerun (a second compiled program) for them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .batch import Params, Static
from .chunks import scan_chunks
from .thresholds import SLICE_BYTES
from .trial import initial_carry, models, packing, reached_goal, sample, trial_stats

__all__ = ["pipelined_iterations", "pipeline_chunk"]


def pipeline_chunk(st: Static, V: int) -> int:
    """Steps per chunk of the scan of V = P x B pipelined runs: its (chunk, V) slices of
    u take at most ``SLICE_BYTES``, so that XLA's CPU runtime runs the body's kernels in
    sequence in the calling thread (8 steps per chunk for 8 float64 runs, 2 for 32)."""
    return max(1, min(st.chunk, SLICE_BYTES // (V * jnp.dtype(st.dtype).itemsize)))


def _tile(p: Params, P: int) -> Params:
    """Each per-run leaf (batch axis last) repeated for the P trials: run b of trial
    p is column p B + b."""
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x] * P, axis=-1), p)


def _trials(st: Static, P: int, p: Params, u, active):
    """P consecutive trials k .. k+P-1 of every run, trial p one sample behind trial
    p - 1. Returns (feed_forward, positions, stats): ``feed_forward(w)`` the feed-forward
    u_{k+w} and ``positions(trial)`` the recorded positions of the trial ``trial``,
    each n x (samples, B) with w, trial (B,) chosen per run, and stats the TrialStats
    of the P trials (leaves (P, ...))."""
    n, B = st.n, active.shape[0]
    pv, V = _tile(p, P), P * B
    C = pipeline_chunk(st, V)
    m = models(st, pv)
    lag = jnp.repeat(jnp.arange(P, dtype=jnp.int32), B)  # (V,) each column's trial p
    steps = -(-(st.samples + P - 1) // C) * C  # whole chunks in which trial P - 1 reaches the last sample
    u_in = jnp.pad(jnp.stack(u, axis=1), ((0, steps - st.samples), (0, 0), (0, 0)))  # (steps, n, B)

    active_v = jnp.concatenate([active] * P)
    table = packing(st, active_v)

    def body(state, xs):
        packed, flight = state
        s, u_s = xs
        j = s - lag
        # trial 0 reads u_k; trial p what trial p - 1 emitted one step earlier
        u_all = jnp.concatenate([u_s, flight[:n, :V - B]], axis=1)  # (n, V), one kernel
        u_j = [u_all[i] for i in range(n)]
        c, u_next = sample(st, pv, m, table.unpack(packed), j, u_j, on_grid=(j >= 0) & (j <= st.N))
        # (2n, V): u_{k+1}(t_j) and the recorded position (the carry's, already
        # materialised) in one write of the scan's output
        row = jnp.stack([*u_next, *c.q_rec])
        return (table.pack(c), row), row

    def chunk(k, state):
        carry, out = state
        start = k * C
        xs = (start + jnp.arange(C, dtype=jnp.int32),
              jax.lax.dynamic_slice_in_dim(u_in, start, C))
        carry, rows_c = jax.lax.scan(body, carry, xs)
        out = tuple(jax.lax.dynamic_update_slice_in_dim(x, rows_c[:, i], start, 0) for i, x in enumerate(out))
        return carry, out

    flight = jnp.zeros((2 * n, V), st.dtype)  # the last row; trials read its u part
    state = ((table.pack(initial_carry(st, active_v)), flight),
             tuple(jnp.zeros((steps, V), st.dtype) for _ in range(2 * n)))
    k_end, ((packed, _), out) = scan_chunks(chunk, lambda s: table.unpack(s[0][0]).alive, steps // C, state)
    c = table.unpack(packed)

    rows, cols = jnp.arange(st.samples)[:, None], jnp.arange(B)
    limit = k_end * C  # the steps the loop computed

    def feed_forward(which):
        """u_{k+w} (n x (samples, B)), w = ``which`` (B,) in 0 .. P per run: trial w - 1
        emitted u_{k+w}(t_j) at step j + w - 1 (column (w - 1) B + b). Samples a trial
        never reached (the loop ended with no run alive) learned nothing: they keep
        its predecessor's u, as a single trial keeps u_k there; so the entry is that
        of the latest trial r <= w that reached sample j (r = 0: u_k itself)."""
        r = jnp.clip(jnp.minimum(which[None, :], limit - rows), 0, P)  # (samples, B)
        at = (jnp.maximum(rows + r - 1, 0), jnp.maximum(r - 1, 0) * B + cols[None, :])
        return tuple(jnp.where(r >= 1, x[at], uk) for x, uk in zip(out[:n], u))

    def positions(trial):
        """The recorded positions of trial ``trial`` (B,) of each run: its sample j was
        emitted at step j + trial; after the loop's end a trial's recorded position
        stays frozen at its last one (as a single trial records it)."""
        steps_of = rows + trial[None, :]  # (samples, B)
        at = trial * B + cols
        return tuple(jnp.where(steps_of < limit, x[steps_of, at[None, :]], final[at][None, :])
                     for x, final in zip(out[n:], c.q_rec))

    split = lambda x: jnp.moveaxis(x.reshape(x.shape[:-1] + (P, B)), -2, 0)
    stats = jax.tree_util.tree_map(split, trial_stats(c))
    return feed_forward, positions, stats


@functools.partial(jax.jit, static_argnames=("st", "P"), donate_argnames=("u",))
def pipelined_iterations(st: Static, P: int, p: Params, u, active, remaining):
    """Trials k .. k+P-1 and their updates for the whole batch (``remaining`` =
    max_iterations - k trials are allowed).

    Returns (u, stats, goal, q, ended): each run's feed-forward for its next trial
    (that of its first trial that met the goal, diverged or was its last, as
    :func:`jilc.engine.iteration.batched_iteration` keeps it; else u_{k+P}), the P trials'
    TrialStats and goal flags (leading axis P), and, for the runs whose last trial
    is one of these (``ended`` (B,) True), that trial's recorded positions q (n x
    (samples, B)): the loop needs no measuring rerun for them.
    """
    feed_forward, positions, stats = _trials(st, P, p, u, active)
    goal = jax.vmap(lambda s: reached_goal(st, p, s, active))(stats)
    last = (jnp.arange(P) == remaining - 1)[:, None]
    terminal = jnp.concatenate([goal | stats.diverged | last, jnp.ones((1, active.shape[0]), bool)])
    keep = jnp.where(active, jnp.argmax(terminal, axis=0), 0)  # (B,) which of u_k .. u_{k+P}
    return feed_forward(keep), stats, goal, positions(jnp.minimum(keep, P - 1)), active & (keep < P)
