"""The learning update from a finished trial's measured samples (an encoder sensor).

With the exact sensor the law (3.2) reads the closed loop's stage at each sample
(the true q' and q''). An encoder measures positions only, so the update runs after
the trial, between trials: the trial records its measured y_j (j = 0..N, frozen
after j*), y' and y'' come from them by the sensor's derivative filter
(:mod:`jilc.engine.components.derivatives`, non-causal), and each run's law adds

    step_j = law(e_j = q_d - y_j, e'_j = q'_d - y'_j, y''_j, Ahat(y_j))    (j < j*)

to u_k(t_j), as the in-trial update does with the exact rates. Every sample's step
depends on that sample's window alone, so Ahat(y_j) and the law are evaluated for
many samples at once (``jax.vmap`` over the sample axis of the per-sample function
with the trial's (B,) shapes). :func:`update` does so in blocks of
``UPDATE_BLOCK`` samples (each block's window rows, rates and steps are small
temporaries, reused from block to block), then the first and last w // 2 samples
from the fit over the first (last) window; :func:`steps` at every sample at once
(the tuner's surrogate differentiates through it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model import _linalg as la
from ..model import closed_form as cf
from ..model import dynamics as dyn
from .closed_loop import Models, Stage
from .components import laws
from .components.derivatives import fit, prefilter, rates, savgol_ends, savgol_inner
from .signals import signals
from .thresholds import UPDATE_BLOCK

__all__ = ["steps", "update"]


def _Ahat(st, m: Models, y) -> list:
    trig = [la.sincos(yi) for yi in y]
    if st.plant.closed_form:
        return cf.mass_matrix_entries(cf.arm_terms(cf.constants(m.estimate), trig[1], trig[2]))
    return dyn.mass_matrix_entries(m.estimate, dyn.chain_kinematics(m.estimate, y, trig))


def _law_steps(st, p, m: Models, j, Y, Yd, Ydd) -> tuple:
    """step (n arrays (L, B), one fusion) of every run's law at the samples ``j`` (L,)
    from their measured positions and rates ``Y``, ``Yd``, ``Ydd`` (L, n, B)."""
    n = st.n
    needs = laws.needs_Ahat(st.laws)

    def one(j, y_j, yd_j, ydd_j):
        q_d, qd_d, qdd_d = signals(st, j.astype(st.dtype) * st.dt_eff)[:3]
        y_j, yd_j, ydd_j = list(y_j), list(yd_j), list(ydd_j)
        x = Stage(qdd=None, Ahat=_Ahat(st, m, y_j) if needs else None,
                  e=[q_d[i] - y_j[i] for i in range(n)], ed=[qd_d[i] - yd_j[i] for i in range(n)],
                  qdd_d=qdd_d, eta=None, extra=None, ydd=ydd_j, ahead=None, fb=None)
        return tuple(laws.step(st.laws, p.law, x))

    # one fusion of the joints (stacked, each joint's row would recompute Ahat and the law)
    return la.tie(jax.vmap(one)(j, Y, Yd, Ydd))


def steps(st, p, m: Models, y) -> jax.Array:
    """step_j (N + 1, n, B) of every run's law from the trial's measured positions ``y``
    (n arrays (samples, B)), at every sample (unmasked)."""
    M = st.N + 1
    Y = jnp.stack([yi[:M] for yi in y], axis=1)  # (N + 1, n, B)
    Yd, Ydd = rates(st.sensor, p.sensor, Y, st.dt_eff)
    return jnp.stack(_law_steps(st, p, m, jnp.arange(M, dtype=jnp.int32), Y, Yd, Ydd), axis=1)


def update(st, p, m: Models, u, y, j_star, active) -> tuple:
    """u_{k+1} (n arrays (samples, B)) from u_k and the trial's measured positions ``y``
    (n arrays (samples, B)); ``j_star`` (B,) the trial's stop sample, N + 1 if none.

    The samples w // 2 .. N - w // 2 in blocks (the fit's full windows), then the
    first and last w // 2 (the fit over the first and last window): the values of
    :func:`steps`, applied where j < j*.
    """
    M, dt = st.N + 1, st.dt_eff
    window, order = fit(st.sensor)
    h = window // 2
    raw = lambda s, L: jnp.stack([jax.lax.dynamic_slice_in_dim(yi, s, L) for yi in y], axis=1)  # noqa: E731
    rows = raw  # what the fit reads: the measured samples, or (``lowpass``) their low-pass
    if st.sensor.derivative == "lowpass":  # zero phase: the whole trial first
        Yf = prefilter(st.sensor, p.sensor, jnp.stack([yi[:M] for yi in y], axis=1))
        rows = lambda s, L: jax.lax.dynamic_slice_in_dim(Yf, s, L)  # noqa: E731

    def apply(u_next, j0, step):  # u_{k+1}(t_j) = u_k(t_j) + step_j where j < j*, for j = j0 ..
        L = step[0].shape[0]
        learns = active & ((j0 + jnp.arange(L, dtype=jnp.int32))[:, None] < j_star)
        out = []
        for i, ui in enumerate(u_next):
            block = jax.lax.dynamic_slice_in_dim(ui, j0, L)
            out.append(jax.lax.dynamic_update_slice_in_dim(ui, jnp.where(learns, block + step[i], block), j0, 0))
        return tuple(out)

    def inner(u_next, j0, L: int):  # samples j0 .. j0 + L - 1, all with full windows
        W = rows(j0 - h, L + 2 * h)  # (L + 2 h, n, B)
        # y' and y'' in one fusion (the window's rows read once)
        Yd, Ydd = la.tie((savgol_inner(W, window, order, 1, dt), savgol_inner(W, window, order, 2, dt)))
        Y = W[h: h + L] if rows is raw else raw(j0, L)
        j = j0 + jnp.arange(L, dtype=jnp.int32)
        return apply(u_next, j0, _law_steps(st, p, m, j, Y, Yd, Ydd))

    interior = M - 2 * h
    L = min(UPDATE_BLOCK, interior)
    blocks, rest = divmod(interior, L)
    u_next = jax.lax.fori_loop(0, blocks, lambda b, un: inner(un, h + b * L, L), tuple(u))
    if rest:
        u_next = inner(u_next, jnp.asarray(h + blocks * L, jnp.int32), rest)
    for j0, W, end in ((0, rows(0, window), 0), (M - h, rows(M - window, window), 1)):  # the ends
        Yd, Ydd = savgol_ends(W, window, order, 1, dt)[end], savgol_ends(W, window, order, 2, dt)[end]
        Y = raw(j0, h)
        j = j0 + jnp.arange(h, dtype=jnp.int32)
        u_next = apply(u_next, jnp.asarray(j0, jnp.int32), _law_steps(st, p, m, j, Y, Yd, Ydd))
    return u_next
