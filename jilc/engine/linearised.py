"""Trial k linearised along itself: the lifted input-to-output map J = dy/du,
matrix-free (the trial-level laws and the certificates, docs/laws.md).

The map u -> y is the engine's own closed loop and RK4, run by the smooth trial
(:func:`jilc.engine.smooth.smooth_trial`, which integrates every run to T: J of a
run cut at j* is read only on j < j*, where its trajectory is the engine trial's).
``jax.linearize`` keeps the trial's linearisation once; J v is its forward product
and J^T w its transpose (``jax.linear_transpose``, i.e. reverse mode): no N x N
matrix is formed.

With an encoder (docs/laws.md#with-measurement-noise) the error the laws learn from is
the measured one, e = q_d - y on the trial's recorded samples; J is still that of the
smooth trial along u_k, which draws no noise (the noise is not an input).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .components.laws import Linearised
from .signals import signals
from .smooth import smooth_trial

__all__ = ["output_map", "linearise"]

_TAU = 1.0  # the smooth trial's stop width: it weighs only the per-sample steps, which J does not read


def output_map(st, p):
    """u (n arrays (N + 1, B)) -> y - q_d on the grid (n arrays (N + 1, B)); its Jacobian is J."""
    return lambda u: tuple(-e for e in smooth_trial(st, p, u, _TAU).e)


def linearise(st, p, u, j_star, y=None) -> Linearised:
    """Trial k of u_k (n arrays (samples, B)) linearised along itself, the error masked to j < j* (B,);
    ``y``: the trial's measured positions (n arrays (samples, B)), whose error q_d - y the laws
    then learn from instead of the smooth trial's."""
    u = tuple(x[: st.N + 1] for x in u)
    y_minus_qd, jvp = jax.linearize(output_map(st, p), u)
    transpose = jax.linear_transpose(jvp, u)
    mask = jnp.arange(st.N + 1)[:, None] < j_star[None, :]
    if y is not None:
        q_d = signals(st, jnp.arange(st.N + 1, dtype=st.dtype) * st.dt_eff)[0]
        y_minus_qd = tuple(yi[: st.N + 1] - qi[:, None] for yi, qi in zip(y, q_d))
    e = tuple(jnp.where(mask, -x, 0.0) for x in y_minus_qd)
    return Linearised(e=e, mask=mask, jvp=jvp, vjp=lambda w: transpose(tuple(w))[0])
