"""The trial with a smooth stop: the engine's closed loop and law, differentiable in the gains.

The engine's trial (:mod:`jilc.engine.trial`) stops at the first sample j* that
violates the run's stop rule and learns on the samples before it: a step function of
the gains, whose gradient is zero or undefined. The smooth trial runs the same
components (the closed loop of :mod:`jilc.engine.closed_loop`: plant, sensor,
feedback (3.1), the one RK4; the learning law (3.2)) over all N + 1 samples with two
changes (docs/model.md#12-the-gain-tuner):

* **Smooth stop.** Each sample gets its stop rule's margin m_j
  (:meth:`jilc.engine.components.StopRule.margin`: BEA eps - ||e_j||, CO the distance
  of the closest joint to its box; no rule: ``NO_MARGIN``). The learning step of
  sample j is weighted by w_j = sigmoid(min_{l <= j} m_l / tau), the weight that the
  trial still runs at j (tau -> 0 gives the hard rule: w_j = 1 for j < j*, else 0).
* **No freezing.** The state integrates on to T.

Each sample's RK4 stages run in one ``lax.scan`` (:func:`jilc.engine.integrate.rk4_scan`),
so reverse mode traces and compiles the closed loop once.

A batch with random draws (:mod:`jilc.engine.components.randomness`: an encoder's
noise, a noise torque, an initial-state error, eta's amplitude) draws trial k's from
each run's key and k, as the engine's trial does. With an encoder the feedback reads
the noisy, quantised positions, and the law's step comes after the trial from the
measured samples (:func:`jilc.engine.measured.steps`), weighted by w_j.

With a sharp tau on a trial that is not cut, its u_{k+1} is the engine's
(tests/test_smooth.py). The gain tuner's surrogate (:mod:`jilc.tune.surrogate`) and
the identification's re-simulated trials (:mod:`jilc.identify.trials`, no stop rule)
are this trial.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .closed_loop import models, stage
from .components import laws, randomness
from .components.registry import select
from .components.sensor import measure, read
from .measured import steps as measured_steps
from .integrate import RK4_NODES, rk4_scan
from .signals import signals
from .statistics import observe

__all__ = ["NO_MARGIN", "SmoothSample", "smooth_trial"]

NO_MARGIN = 1e3  # [rad] the margin of a run without a stop rule: its weight is 1
_TINY = 1e-24  # keeps ||e|| smooth at a zero error (trial 0 starts on q_d)


class SmoothSample(NamedTuple):
    """What the smooth trial emits per sample j (each (N+1, ...) after the scan)."""

    u_next: tuple  # n x (B,) u_k(t_j) + w_j (the law's step)
    e: tuple  # n x (B,) q_d - y
    log_w: jax.Array  # (B,) log w_j
    y: tuple | None  # n x (B,) with ``record``: the measured output, its rates and the command
    yd: tuple | None
    ydd: tuple | None
    command: tuple | None  # n x (B,) u_k(t_j) + (3.1), the disturbance excluded


def _sample(st, p, m, tau, record, carry, xs):
    """Sample j: ``substeps`` RK4 steps (ZOH of u_k(t_j)) in one scan of the closed loop,
    which also keeps what evaluation 0 (the closed loop at x_j) gives the law and the
    stop rule; then the margin, the weight and u_{k+1}(t_j) (with an encoder, u_k(t_j):
    its step comes after the trial)."""
    n, d = st.n, p.plant.disturbance
    (q, qd), run_min = carry
    j, u_j, w = xs
    u_j = list(u_j)
    w = None if w is None else randomness.SampleDraw(*[None if x is None else list(x) for x in w])
    offline = st.sensor.offline
    t = j.astype(st.dtype) * st.dt_eff
    h = st.dt_eff / st.substeps
    nodes = jnp.asarray(RK4_NODES, st.dtype)

    def field(r, y, kept):
        sig = signals(st, t + (r // 4 + nodes[r % 4]) * h)
        x = stage(st, p, m, u_j, sig, list(y[0]), list(y[1]), keep_Ahat=laws.needs_Ahat(st.laws) and not offline,
                  w=w)
        y_m, yd_m, _ = measure(st.plant, d, sig, list(y[0]), list(y[1]))
        if w is not None:  # the encoder's reading
            y_m = read(st.sensor, p.sensor, y_m, w.noise)
        law_step = [jnp.zeros_like(e) for e in x.e] if offline else laws.step(st.laws, p.law, x)
        now = (tuple(law_step), tuple(x.e), tuple(y_m), tuple(yd_m), tuple(x.ydd),
               tuple(u_j[i] + x.fb[i] for i in range(n)))
        kept = jax.tree_util.tree_map(lambda a, b: jnp.where(r == 0, a, b), now, kept)
        return (tuple(y[1]), tuple(x.qdd)), kept

    zeros = tuple(jnp.zeros_like(x) for x in q)
    (q, qd), (step, e, y, yd, ydd, command) = rk4_scan(field, (tuple(q), tuple(qd)), h, st.substeps,
                                                       (zeros,) * 6)
    norm_e = jnp.sqrt(sum(ei * ei for ei in e) + _TINY)
    obs = observe(p.stop, list(y), list(e), norm_e)
    margin = select(p.stop.rule, [rule.margin(p.stop, obs) for rule in st.stop_rules],
                    default=lambda: jnp.full_like(norm_e, NO_MARGIN))
    run_min = jnp.minimum(run_min, jnp.full_like(norm_e, NO_MARGIN) if margin is None else margin)
    log_w = jax.nn.log_sigmoid(run_min / tau)
    w = jnp.exp(log_w)
    u_next = tuple(u_j[i] + w * step[i] for i in range(n))
    rec = (y, yd, ydd, command) if record else (y if offline else None, None, None, None)
    return ((q, qd), run_min), SmoothSample(u_next, e, log_w, *rec)


def smooth_trial(st, p, u, tau: float, *, record: bool = False, remat_sample: bool = False,
                 trial=None) -> SmoothSample:
    """One trial of every run with the smooth stop, over all N + 1 samples.

    Args:
      st, p: a batch's static part and per-run parameters (:func:`jilc.engine.batch.prepare`;
        the gains in ``p`` may be traced: the trial is differentiable in them).
      u: n arrays (N + 1, B), the feed-forward u_k on the grid.
      tau: the sigmoid's width on the margin [rad].
      record: also emit the measured output, its rates and the command per sample.
      remat_sample: ``jax.checkpoint`` each sample (less memory in reverse mode).
      trial: (B,) int, each run's trial index k: a batch with random draws draws
        trial k's; None draws nothing (the noise-free trial, the linearised map's).

    Returns:
      :class:`SmoothSample` whose leaves have the sample axis first: (N + 1, B);
      with an encoder, ``y`` holds the measured positions also without ``record``.
    """
    M = st.N + 1
    draws = None
    if st.draws and trial is not None:
        draws = randomness.draw(st, p, jnp.asarray(trial, jnp.int32))
        p = randomness.with_amplitude(p, draws)  # this trial's amplitude of eta
    m = models(st, p)
    B = u[0].shape[-1]
    q_d0, qd_d0 = signals(st, jnp.asarray(0.0, st.dtype))[:2]  # (3.4): every trial starts on x_d(0)
    q0 = tuple(jnp.broadcast_to(x, (B,)) for x in q_d0)
    if draws is not None and draws.initial is not None:  # q_k(0) = q_d(0) + delta_k
        q0 = tuple(q0[i] + draws.initial[i] for i in range(st.n))
    carry = ((q0, tuple(jnp.broadcast_to(x, (B,)) for x in qd_d0)), jnp.full((B,), NO_MARGIN, st.dtype))
    body = lambda c, xs: _sample(st, p, m, tau, record, c, xs)  # noqa: E731
    if remat_sample:
        body = jax.checkpoint(body)
    js = jnp.arange(M, dtype=jnp.int32)
    rows = randomness.sample_rows(draws)
    rows = None if rows is None else jax.tree_util.tree_map(lambda x: x[:M], rows)
    _, out = jax.lax.scan(body, carry, (js, tuple(x[:M] for x in u), rows))
    if st.sensor.offline:  # the law's step from the measured samples, weighted by w_j
        step = measured_steps(st, p, m, out.y)
        w = jnp.exp(out.log_w)
        out = out._replace(u_next=tuple(u[i][:M] + w * step[:, i] for i in range(st.n)))
    return out
