"""Disturbances that do not repeat from trial to trial, beside the recurring eta (3.7).

Kind ``none`` (:class:`Repeating`, the paper's): every trial sees the same eta and
starts at q_d(0) (3.4). Kind ``varying`` (:class:`Varying`) adds, per run and trial k,

* a random amplitude of eta: scale_k = scale (1 + sigma_a xi_k), xi_k ~ N(0, 1);
* a band-limited noise torque w_k(t_j) = sigma_w,i g LP(z)_j, z white N(0, 1) per
  sample and joint, LP the zero-phase Butterworth of order 2 at the run's cutoff
  f_c (:mod:`.q_filter`) and g = 1 / sqrt(2 B dt), B = (3 pi / (8 sqrt 2)) f_c the
  equivalent noise bandwidth of the forward-backward pass (|H|^4), so that sigma_w
  is the torque's standard deviation whatever dt (for f_c well below Nyquist; the
  white noise spans three trial lengths and the middle one is kept, so the filter's
  start-up transients stay outside the trial); held
  over each sample interval and added to the joint torque (after the actuator);
* an initial-state error q_k(0) = q_d(0) + delta_k, delta_k ~ N(0, diag(sigma_0^2)).

Every draw comes from the run's key folded with the trial index (:mod:`.randomness`).
The sigmas are per-run leaves (0: that part is off for the run).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax

from .q_filter import QParams

__all__ = ["Repeating", "Varying", "VariationParams"]


@dataclasses.dataclass(frozen=True)
class Repeating:
    """The paper's disturbance: the same in every trial."""

    name: str = "none"
    amplitude: bool = False
    torque: bool = False
    initial: bool = False

    @property
    def any(self) -> bool:
        return self.amplitude or self.torque or self.initial


@dataclasses.dataclass(frozen=True)
class Varying(Repeating):
    """Per-trial random parts; each flag says some run of the batch has that part."""

    name: str = "varying"


class VariationParams(NamedTuple):
    """Per-run parameters of the trial-varying parts (batch axis last)."""

    amplitude: jax.Array  # (B,) sigma_a: relative std of eta's amplitude per trial
    torque: tuple  # n x (B,) sigma_w [N m]: the band-limited noise torque's std
    torque_lowpass: QParams | None  # the noise torque's Butterworth (per-run cutoff [Hz])
    torque_gain: jax.Array | None  # (B,) g: the low-passed unit white noise's gain to unit variance
    initial: tuple  # n x (B,) sigma_0 [rad]: std of the initial-state error
