"""Controller timing: the paper's continuous feedback, or a digital controller.

Kind ``continuous`` (:class:`Continuous`, the paper's and the default): the feedback
(3.1) is evaluated at every RK4 stage. Kind ``digital`` (:class:`Digital`): the
controller runs at a control period of ``period`` samples (a multiple of the
sample step dt): at each control sample t_c it computes (3.1) from the measured
y(t_c) and a velocity, and the actuator holds that torque (zero-order hold) until
the next one; with an input delay of d control samples (a per-run leaf, at most
``max_delay``) the torque applied over [t_c, t_c + period dt) is the one computed
at t_{c - d} (zero before the first). The velocity is the exact y' with the exact
sensor; with an encoder it is the causal filtered difference

    v_c = a v_{c-1} + (1 - a) (y_c - y_{c-1}) / (period dt),

a = exp(-2 pi f_v period dt) for the run's cutoff f_v (a = 0: the plain difference).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Continuous", "Digital", "TimingParams", "Hold", "initial", "velocity", "push"]


@dataclasses.dataclass(frozen=True)
class Continuous:
    """The paper's feedback, continuous (every RK4 stage)."""

    name: str = "continuous"
    digital: bool = False


@dataclasses.dataclass(frozen=True)
class Digital:
    """A digital controller: (3.1) at every ``period``-th sample, held, delayed."""

    name: str = "digital"
    digital: bool = True
    period: int = 1  # control period [samples]
    max_delay: int = 0  # the largest input delay of the batch [control samples]
    estimate_velocity: bool = False  # an encoder: the velocity by a filtered difference


class TimingParams(NamedTuple):
    """Per-run timing parameters (batch axis last)."""

    delay: jax.Array  # (B,) int32 input delay d [control samples]
    alpha: jax.Array  # (B,) the velocity filter's a


class Hold(NamedTuple):
    """The digital controller's state in a trial's carry."""

    slots: tuple  # max_delay + 1 torques, each n x (B,): slot i was computed i control samples ago
    y_prev: tuple | None  # n x (B,) the last control sample's measured position (encoder)
    v: tuple | None  # n x (B,) the velocity estimate (encoder)


def initial(kind: Digital, q0, qd0) -> Hold:
    """Before sample 0: no torque computed yet; the velocity estimate at q'_d(0)."""
    zero = tuple(jnp.zeros_like(x) for x in q0)
    est = kind.estimate_velocity
    return Hold(slots=tuple(zero for _ in range(kind.max_delay + 1)),
                y_prev=tuple(q0) if est else None, v=tuple(qd0) if est else None)


def velocity(kind: Digital, p: TimingParams, h: Hold, y, control, dt: float) -> tuple:
    """(v, y_prev) after sample j: updated at a control sample, else as they were."""
    Tc = kind.period * dt
    v = tuple(jnp.where(control, p.alpha * h.v[i] + (1.0 - p.alpha) * (y[i] - h.y_prev[i]) / Tc, h.v[i])
              for i in range(len(y)))
    return v, tuple(jnp.where(control, y[i], h.y_prev[i]) for i in range(len(y)))


def push(kind: Digital, p: TimingParams, h: Hold, fb_new, control) -> tuple:
    """(the applied torque n x (B,), the slots after sample j): at a control sample the
    new torque enters slot 0 and the others move one on; the applied torque is slot d."""
    n = len(fb_new)
    if kind.max_delay == 0:
        slots = (tuple(jnp.where(control, fb_new[i], h.slots[0][i]) for i in range(n)),)
    else:
        shifted = (tuple(fb_new),) + h.slots[:-1]
        slots = tuple(tuple(jnp.where(control, s[i], old[i]) for i in range(n)) for s, old in zip(shifted, h.slots))
    applied = list(slots[0])
    for d in range(1, kind.max_delay + 1):
        applied = [jnp.where(p.delay == d, slots[d][i], applied[i]) for i in range(n)]
    return applied, slots
