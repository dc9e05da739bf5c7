"""The learning update from a finished trial's measured samples (an encoder sensor).

With the exact sensor the law (3.2) reads the closed loop's stage at each sample
(the true q' and q''). An encoder measures positions only, so the update runs after
the trial, between trials: the trial records its measured y_j (j = 0..N, frozen
after j*), y' and y'' come from them by the sensor's derivative filter
(:mod:`jilc.engine.components.derivatives`, non-causal), and each run's law adds

    step_j = law(e_j = q_d - y_j, e'_j = q'_d - y'_j, y''_j, Ahat(y_j))    (j < j*)

to u_k(t_j), as the in-trial update does with the exact rates. Every sample's step
depends on that sample alone, so Ahat(y_j) and the law are evaluated for all the
samples at once (``jax.vmap`` over the sample axis of the per-sample function with
the trial's (B,) shapes: one vectorised pass, no scan).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model import _linalg as la
from ..model import closed_form as cf
from ..model import dynamics as dyn
from .closed_loop import Models, Stage
from .components import laws
from .components.derivatives import rates
from .signals import signals

__all__ = ["steps", "update"]


def _Ahat(st, m: Models, y) -> list:
    trig = [la.sincos(yi) for yi in y]
    if st.plant.closed_form:
        return cf.mass_matrix_entries(cf.arm_terms(cf.constants(m.estimate), trig[1], trig[2]))
    return dyn.mass_matrix_entries(m.estimate, dyn.chain_kinematics(m.estimate, y, trig))


def steps(st, p, m: Models, y) -> jax.Array:
    """step_j (N + 1, n, B) of every run's law from the trial's measured positions ``y``
    (n arrays (samples, B)), at every sample (unmasked)."""
    n, M = st.n, st.N + 1
    Y = jnp.stack([yi[:M] for yi in y], axis=1)  # (N + 1, n, B)
    Yd, Ydd = rates(st.sensor, p.sensor, Y, st.dt_eff)
    needs = laws.needs_Ahat(st.laws)

    def one(j, y_j, yd_j, ydd_j):
        q_d, qd_d, qdd_d = signals(st, j.astype(st.dtype) * st.dt_eff)[:3]
        y_j, yd_j, ydd_j = list(y_j), list(yd_j), list(ydd_j)
        x = Stage(qdd=None, Ahat=_Ahat(st, m, y_j) if needs else None,
                  e=[q_d[i] - y_j[i] for i in range(n)], ed=[qd_d[i] - yd_j[i] for i in range(n)],
                  qdd_d=qdd_d, eta=None, extra=None, ydd=ydd_j, ahead=None, fb=None)
        return jnp.stack(laws.step(st.laws, p.law, x))

    return jax.vmap(one)(jnp.arange(M, dtype=jnp.int32), Y, Yd, Ydd)


def update(st, p, m: Models, u, y, j_star, active) -> tuple:
    """u_{k+1} (n arrays (samples, B)) from u_k and the trial's measured positions ``y``
    (n arrays (samples, B)); ``j_star`` (B,) the trial's stop sample, N + 1 if none."""
    M = st.N + 1
    step = steps(st, p, m, y)
    learns = active & (jnp.arange(M, dtype=jnp.int32)[:, None] < j_star)  # (N + 1, B): j < j*
    return tuple(jax.lax.dynamic_update_slice_in_dim(ui, jnp.where(learns, ui[:M] + step[:, i], ui[:M]), 0, 0)
                 for i, ui in enumerate(u))
