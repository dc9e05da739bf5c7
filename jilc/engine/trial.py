"""One ILC trial for a whole batch, composed of the trial's components.

A trial (docs/model.md#4-one-trial) runs over the N + 1 samples of the grid in
masked chunks (:mod:`jilc.engine.chunks`). The batch's static part names a kind of
each component (:mod:`jilc.engine.components`: plant, sensor, feedback, stop rules,
learning law) and its per-run parameters are theirs. At sample j the scan body
(:func:`sample`) is a list of named steps, each under ``jax.named_scope`` (a
profile of the compiled trial reads as these steps):

1. ``signals``: the reference (3.3) and disturbance (3.7) at the sample's stage times;
2. ``observe``: the sensor's measured output y_j, its error e_j and ||e_j||;
3. ``closed_loop``: :func:`jilc.engine.closed_loop.stage` at x_j: the feedback (3.1),
   the true acceleration q''_j and Ahat(y_j). This is both the first RK4 stage and
   the y''_j of the learning law (3.2): learning costs no extra dynamics evaluation
   and no trajectory is stored;
4. ``stop_rule``: each run's stop rule on the sample (cut, and the joint that caused
   it) and the divergence guard;
5. ``statistics``: error maxima over the measured samples 0..j*, and the excursions
   outside the eps-hypercylinder and the CO box (tracked for every run);
6. ``learning_law``: u_{k+1}(t_j) for j < j*, each run's law (3.2 or another,
   :mod:`jilc.engine.components.laws`);
7. ``integrate``: :func:`jilc.engine.closed_loop.advance`, ``substeps`` RK4 steps to
   t_{j+1} with u_k(t_j) held (ZOH); a run that is not alive keeps its state
   (frozen after j*).

Every per-run array has the batch axis B last (q is a tuple of n arrays (B,)).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model import _linalg as la
from .carry import Carry, Packing, Status, TrialStats
from .chunks import scan_chunks
from .closed_loop import Models, advance, models, stage
from .components import laws
from .components.registry import select
from .components import timing
from .components.randomness import sample_block
from .components.sensor import measure, read
from .signals import signals, stage_signals
from .statistics import excursions, no_excursion, observe, reached_goal, trial_stats, update_statistics
from .thresholds import UNROLL_SUBSTEPS

__all__ = ["Status", "Carry", "TrialStats", "Models", "models", "initial_carry", "packing", "sample",
           "trial_stats", "reached_goal", "make_trial", "stop_check", "SAMPLE_STEPS"]

# The named steps of a sample, in order (each a jax.named_scope: a profile reports them).
SAMPLE_STEPS = ("signals", "observe", "closed_loop", "stop_rule", "statistics", "learning_law", "integrate",
                "carry")


def initial_carry(st, active, initial=None) -> Carry:
    """The carry at sample 0 of a trial: x_k(0) = x_d(0) (3.4), or q_k(0) = q_d(0) +
    ``initial`` (n x (B,), the trial's initial-state error); inactive runs FINISHED."""
    n, B = st.n, active.shape[0]
    q_d0, qd_d0 = signals(st, jnp.asarray(0.0, st.dtype))[:2]
    q0 = tuple(jnp.broadcast_to(q_d0[i], (B,)) for i in range(n))
    if initial is not None:
        q0 = tuple(q0[i] + initial[i] for i in range(n))
    return Carry(
        q=q0, qd=tuple(jnp.broadcast_to(qd_d0[i], (B,)) for i in range(n)),
        max_abs=tuple(jnp.zeros((B,), st.dtype) for _ in range(n)),
        norm_max=jnp.zeros((B,), st.dtype), q_rec=q0,
        status=jnp.where(active, Status.ALIVE, Status.FINISHED).astype(jnp.int32),
        j_star=jnp.full((B,), st.N + 1, jnp.int32), stop_joint=jnp.full((B,), -1, jnp.int32),
        cylinder=no_excursion(st.dtype, B), box=no_excursion(st.dtype, B),
        saturated=jnp.zeros((B,), jnp.int32) if st.actuator.limits else None,
        hold=timing.initial(st.timing, q0, [jnp.broadcast_to(qd_d0[i], (B,)) for i in range(n)])
        if st.timing.digital else None,
        tau=tuple(jnp.zeros((B,), st.dtype) for _ in range(n)) if st.actuator.rate else None,
    )


def packing(st, active) -> Packing:
    """The field table of the batch's carry (:class:`jilc.engine.carry.Packing`)."""
    return Packing.of(jax.eval_shape(lambda a: initial_carry(st, a), active))


def stop_check(st, p, obs, q, qd, qdd, sample_alive) -> tuple:
    """Each run's stop rule on its sample, and the divergence guard.

    Returns (cut, diverged, joint), each (B,): a finite sample that violates the run's
    rule is a cut, whatever its size; a non-finite one, or one beyond the guard
    (|q_i| or |q'_i| > ``guard``) without a cut, is a divergence.
    """
    checks = [rule.check(p.stop, obs) for rule in st.stop_rules]
    cut = select(p.stop.rule, [c for c, _ in checks], default=lambda: False)
    joint = select(p.stop.rule, [j for _, j in checks])
    cut = jnp.zeros_like(sample_alive) if cut is None else cut
    joint = jnp.zeros(jnp.shape(obs.norm_e), jnp.int32) if joint is None else joint
    finite = jnp.isfinite(obs.norm_e)
    within = jnp.ones_like(sample_alive)
    for i in range(st.n):
        finite = finite & jnp.isfinite(qd[i]) & jnp.isfinite(qdd[i])
        within = within & (jnp.abs(q[i]) <= p.guard) & (jnp.abs(qd[i]) <= p.guard)
    cut = sample_alive & cut & finite
    diverged = sample_alive & ~cut & ~(finite & within)
    return cut, diverged, joint


def sample(st, p, m: Models, c: Carry, j, u_j, on_grid=None, w=None):
    """Sample j of every run: the named steps of the module doc; returns (carry, u_{k+1}(t_j)).

    ``j`` is the sample index, a scalar or one per run (a pipeline's trials are at
    different samples, see ``engine/pipeline.py``); ``on_grid`` (B,) marks the runs
    whose j is a sample of the grid (default: j <= N); ``w`` the sample's draws
    (:class:`jilc.engine.components.randomness.SampleDraw`), None without any.
    """
    n = st.n
    with jax.named_scope("signals"):
        t = j.astype(st.dtype) * st.dt_eff
        sig = stage_signals(st, t, min(st.substeps, UNROLL_SUBSTEPS))  # time-only, every stage
    with jax.named_scope("observe"):
        alive = c.alive & ((j <= st.N) if on_grid is None else on_grid)  # samples past N only pad the last chunk
        y = measure(st.plant, p.plant.disturbance, sig[0], list(c.q), list(c.qd))[0]
        if w is not None:  # the encoder's reading, one fusion for the joints (it has many users)
            y = la.tie(read(st.sensor, p.sensor, y, w.noise))
        # ||e|| of the sampled output is materialised with the first stage (a square
        # root with several users would be a kernel of its own).
        norm_e = jnp.sqrt(sum((sig[0][0][i] - y[i]) ** 2 for i in range(n)))
    hold = yd_fb = velocity = None
    if st.timing.digital:  # the controller's sample: (3.1) computed, held, delayed (components/timing.py)
        control = (j % st.timing.period) == 0
        if st.timing.estimate_velocity:
            velocity = la.tie(timing.velocity(st.timing, p.timing, c.hold, y, control, st.dt_eff))  # one fusion
            yd_fb = list(velocity[0])
        hold = lambda fb: timing.push(st.timing, p.timing, c.hold, fb, control)  # noqa: E731
    rate = (list(c.tau), j == 0) if st.actuator.rate else None  # the rate band around the last sample's torque
    with jax.named_scope("closed_loop"):
        x = stage(st, p, m, u_j, sig[0], list(c.q), list(c.qd), keep_Ahat=laws.needs_Ahat(st.laws), extra=norm_e,
                  ahead=0.5 * (st.dt_eff / st.substeps), w=w, hold=hold, yd_fb=yd_fb, rate=rate)
    obs = observe(p.stop, y, x.e, x.extra)
    with jax.named_scope("stop_rule"):
        cut, diverged, joint = stop_check(st, p, obs, c.q, c.qd, x.qdd, alive)
    with jax.named_scope("statistics"):
        sampled = alive & ~diverged  # the measured samples 0..j*
        max_abs, norm_max, q_rec = update_statistics(c, obs, sampled)
        stopped = cut | diverged
        # The stop rules' outcome and the excursions get a fusion of their own (inside
        # the sample's last ties XLA would materialise the position rows as kernels of
        # their own); the mask of the runs that learn, read by many fusions, with them.
        status = jnp.where(cut, Status.CUT, jnp.where(diverged, Status.DIVERGED, c.status)).astype(jnp.int32)
        j_star = jnp.where(stopped, j, c.j_star).astype(jnp.int32)
        stop_joint = jnp.where(cut, joint, c.stop_joint).astype(jnp.int32)
        cylinder, box, learns, status, j_star, stop_joint = la.tie(
            (*excursions(p.stop, c, obs, sampled), alive & ~stopped, status, j_star, stop_joint))
    with jax.named_scope("learning_law"):
        u_next = laws.update(st.laws, p.law, u_j, x, learns)  # each run's law, by its code
    with jax.named_scope("integrate"):
        q_new, qd_new = advance(st, p, m, u_j, sig, list(c.q), list(c.qd), x.qdd, t, x.ahead, w=w,
                                fb=x.fb if st.timing.digital else None, rate=rate)
    with jax.named_scope("carry"):
        c = Carry(
            q=tuple(jnp.where(learns, q_new[i], c.q[i]) for i in range(n)),  # frozen after j*
            qd=tuple(jnp.where(learns, qd_new[i], c.qd[i]) for i in range(n)),
            max_abs=max_abs, norm_max=norm_max, q_rec=q_rec, status=status,
            j_star=j_star, stop_joint=stop_joint, cylinder=cylinder, box=box,
            saturated=None if x.saturated is None else c.saturated + (sampled & x.saturated).astype(jnp.int32),
            hold=None if hold is None else timing.Hold(
                slots=x.held, y_prev=None if velocity is None else velocity[1],
                v=None if velocity is None else velocity[0]),
            tau=None if rate is None else tuple(x.tau),
        )
        if st.tie:  # what the sample emits, in three more fusions of at most 7 outputs (one
            # fusion of all of them, of two dtypes, compiles to scalar code; these vectorise)
            q, qd = la.tie((c.q, c.qd))
            max_abs, norm_max, q_rec = la.tie((c.max_abs, c.norm_max, c.q_rec))
            u_next = la.tie(u_next)
            c = c._replace(q=q, qd=qd, max_abs=max_abs, norm_max=norm_max, q_rec=q_rec)
    return c, u_next


def make_trial(st):
    """The pure trial function for the static configuration ``st`` (see the module doc)."""
    n = st.n

    def trial(p, u, active, record: bool, learn: bool = True, q_base=None, draws=None):
        """One trial k for every run; returns (u_{k+1}, TrialStats, q trajectory or None).

        With ``learn`` False the trial only measures (u_{k+1} is u_k, and no second
        feed-forward is allocated on device).

        Args:
          u: tuple of n arrays (samples, B), the feed-forward u_k on the grid.
          active: (B,) bool; inactive runs are FINISHED from sample 0.
          q_base: with ``record``, n arrays (samples, B) that the recorded positions
            are written into for the active runs; the inactive runs' columns are
            returned as they came (default zeros).
          draws: the trial's random draws (:func:`jilc.engine.components.randomness.draw`),
            None without any.
        """
        C = st.chunk
        m = models(st, p)
        table = packing(st, active)

        def body(packed, xs):
            j, u_j, w_j = xs
            w_j = None if w_j is None else type(w_j)(*[None if x is None else list(x) for x in w_j])
            c, u_next = sample(st, p, m, table.unpack(packed), j, list(u_j), w=w_j)
            # one (n, B) row per sample: one write of the scan's output instead of n; a
            # recording trial's (2n, B) row adds the carry's (already materialised)
            # recorded positions; a trial that only measures emits those alone (no law)
            rows = ([*u_next] if learn else []) + ([*c.q_rec] if record else [])
            return table.pack(c), jnp.stack(rows) if rows else None

        def chunk(k, state):  # the next C samples of every run
            packed, u_next, traj = state
            start = k * C
            js = start + jnp.arange(C, dtype=jnp.int32)
            u_c = tuple(jax.lax.dynamic_slice_in_dim(x, start, C) for x in u)
            w_c = sample_block(st, p, draws, start, C)  # the chunk's rows of the draws
            packed, rows_c = jax.lax.scan(body, packed, (js, u_c, w_c))
            at = n if learn else 0  # the recorded rows' first index
            u_c = tuple(rows_c[:, i] for i in range(n)) if learn else None
            q_c = tuple(rows_c[:, at + i] for i in range(n)) if record else None
            if learn:
                u_next = tuple(jax.lax.dynamic_update_slice_in_dim(x, y, start, 0) for x, y in zip(u_next, u_c))
            if record:
                traj = tuple(jax.lax.dynamic_update_slice_in_dim(
                    x, jnp.where(active, y, jax.lax.dynamic_slice_in_dim(x, start, C)), start, 0)
                    for x, y in zip(traj, q_c))
            return packed, u_next, traj

        # Samples never reached keep u_k (no learning at or after j*).
        state = (table.pack(initial_carry(st, active, None if draws is None else draws.initial)),
                 tuple(jnp.copy(x) for x in u) if learn else None,
                 (tuple(jnp.zeros_like(x) for x in u) if q_base is None else tuple(q_base)) if record else None)
        k_end, (packed, u_next, q_traj) = scan_chunks(chunk, lambda s: table.unpack(s[0]).alive,
                                                      st.samples // C, state)
        c = table.unpack(packed)
        if record:  # after the last chunk run, the recorded position stays frozen: the
            # chunks not run are written in place (none when the trial ran to its end)
            def freeze(k, traj):
                start = k * C
                return tuple(jax.lax.dynamic_update_slice_in_dim(
                    x, jnp.where(active, c.q_rec[i], jax.lax.dynamic_slice_in_dim(x, start, C)), start, 0)
                    for i, x in enumerate(traj))

            q_traj = jax.lax.fori_loop(k_end, st.samples // C, freeze, q_traj)
        return (u_next if learn else u), trial_stats(c), q_traj

    return trial
