"""The actuator: what of the total command u_k(t_j) + u_fb reaches the joints.

The ideal actuator of the paper passes the command on unchanged. The saturating one
clips each joint's total command (feed-forward plus the feedback (3.1)) to its limit,

    tau_i = min(max(u_k,i(t) + u_fb,i(t), -tau_max,i), tau_max,i),

at every RK4 stage, before the disturbance torque (an external torque, not the
motor's) is added. With a rate limit r_i (|d tau_i / dt| <= r_i) the torque moves
at most r_i dt per sample: at every RK4 stage of the sample interval [t_j, t_{j+1})
the clipped command is clipped again to within r_i dt of the torque applied at
sample j - 1,

    tau_i = min(max(tau_i, tau_i(t_{j-1}) - r_i dt), tau_i(t_{j-1}) + r_i dt),

(sample 0 is free: no torque was applied before it). Under a digital controller
(zero-order hold) the command is constant over each interval, so the applied torque
is a staircase whose steps are at most r_i dt. The limits are per-run leaves
(n x (B,), inf: that joint is not limited), so a sweep over limits is one compiled
call. A trial counts the measured samples at which some joint's command is beyond
its limit or its rate band (the time saturated).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple


import jax.numpy as jnp

__all__ = ["ActuatorParams", "Ideal", "Saturating", "command", "as_params"]


class ActuatorParams(NamedTuple):
    """Per-run torque limits: n entries (B,) [N m], inf where a joint is unlimited."""

    tau_max: tuple
    rate_step: tuple | None = None  # n x (B,) r_i dt [N m]: the most a torque moves per sample (inf: free)


@dataclasses.dataclass(frozen=True)
class Ideal:
    """The paper's actuator: the command reaches the joints unchanged."""

    name: str = "none"
    limits: bool = False
    rate: bool = False


@dataclasses.dataclass(frozen=True)
class Saturating:
    """Per-joint saturation of the total command at the run's tau_max."""

    name: str = "saturation"
    limits: bool = True
    rate: bool = False  # some run of the batch has a rate limit (the trial carries the applied torque)


def command(kind, p: ActuatorParams | None, u_j, fb, prev=None, free=None) -> tuple:
    """(tau, saturated): the joint torques of the command u_j + fb (n x (B,)), and (B,)
    whether some joint's command is beyond its limit or its rate band (None for the
    ideal actuator). ``prev``: the torque applied at the previous sample (n x (B,),
    a rate-limited actuator); ``free``: (B,) the runs at sample 0 (no band)."""
    n = len(u_j)
    total = [u_j[i] + fb[i] for i in range(n)]
    if not kind.limits:
        return total, None
    tau = [jnp.clip(total[i], -p.tau_max[i], p.tau_max[i]) for i in range(n)]
    beyond = jnp.abs(total[0]) > p.tau_max[0]
    for i in range(1, n):
        beyond = beyond | (jnp.abs(total[i]) > p.tau_max[i])
    if kind.rate and prev is not None:
        step = [jnp.where(free, jnp.inf, p.rate_step[i]) for i in range(n)]
        banded = [jnp.clip(tau[i], prev[i] - step[i], prev[i] + step[i]) for i in range(n)]
        for i in range(n):
            beyond = beyond | (banded[i] != tau[i])
        tau = banded
    return tau, beyond


def as_params(tau_max, dtype) -> ActuatorParams:
    """(B, n) limits as :class:`ActuatorParams` (no rate limit)."""
    return ActuatorParams(tau_max=tuple(jnp.asarray(tau_max[:, i], dtype) for i in range(tau_max.shape[1])))



