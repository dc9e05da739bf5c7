"""The sensor: what the controller (3.1), the stop rules and the law (3.2) see.

The exact sensor of the paper (``exact``, the default) measures the simulation's
state: y = q, y' = q' and y'' = q''. A disturbance placed on the output
(:mod:`.plant`) offsets the measurement: y = q + scale eta(t), with eta's exact
derivatives in y' and y''.

The encoder sensor (``encoder``, :class:`Encoder`) measures positions only:

    y_j = Q_delta(q(t_j) + n_j),   n_j ~ N(0, diag(sigma^2)) per joint,

with Q_delta(x) = delta round(x / delta) the encoder's quantisation (delta = 0: none);
the noise n_j is drawn per run, trial and sample (:mod:`.randomness`) and held over
the sample interval (the continuous feedback (3.1) reads Q(q(t) + n_j) and the true
q'). The learning update reads q' and q'' from the finished trial's measured
samples (:mod:`.derivatives`: non-causal, the update runs between trials). sigma
and delta are per-run leaves, so a sweep over noise levels is one compiled call.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .plant import OUTPUT, DisturbanceParams, Plant, placed
from .q_filter import QParams

__all__ = ["ExactSensor", "Encoder", "SensorParams", "DERIVATIVES", "measure", "read", "quantise"]

DERIVATIVES = ("central", "savgol", "lowpass")  # the learning update's q', q'' from measured samples


@dataclasses.dataclass(frozen=True)
class ExactSensor:
    """The sensor's static kind: the exact state (plus an output disturbance where placed)."""

    name: str = "exact"
    noisy: bool = False  # the sensor draws noise (randomness.Draws.noise)
    offline: bool = False  # the learning update reads rates from the trial's measured samples


@dataclasses.dataclass(frozen=True)
class Encoder:
    """Positions only, with Gaussian noise and quantisation; the update's q', q'' by
    ``derivative`` (central differences, a Savitzky-Golay fit of ``window`` samples and
    degree ``polyorder``, or a zero-phase Butterworth low-pass then central differences)."""

    name: str = "encoder"
    derivative: str = "savgol"
    window: int = 21  # Savitzky-Golay window (odd)
    polyorder: int = 3  # Savitzky-Golay degree (>= 2, < window)
    quantised: bool = False  # some run of the batch quantises (else no rounding is compiled)
    noisy: bool = True
    offline: bool = True


class SensorParams(NamedTuple):
    """Per-run encoder parameters (batch axis last)."""

    sigma: tuple  # n x (B,) noise standard deviation [rad], >= 0
    quantum: tuple  # n x (B,) encoder resolution delta [rad], 0: none
    lowpass: QParams | None = None  # the ``lowpass`` derivative's Butterworth, per-run cutoff


def measure(plant: Plant, d: DisturbanceParams, sig, q, qd) -> tuple:
    """(y, y', y'' - q''): the measured output and its derivatives' offsets from the state.

    ``sig`` are the time signals (:func:`jilc.engine.signals.signals`): with an output
    disturbance in the batch, eta, eta' and eta'' are its entries 3-5.
    """
    if OUTPUT not in plant.placements:
        return q, qd, None
    n = len(q)
    off, off_d, off_dd = (placed(plant, d, OUTPUT, [d.scale * x[i] for i in range(n)]) for x in sig[3:6])
    return [q[i] + off[i] for i in range(n)], [qd[i] + off_d[i] for i in range(n)], off_dd


def read(kind, p: SensorParams | None, y, noise) -> list:
    """The encoder's reading Q_delta(y + n_j) of the output ``y`` (n x (B,)); the exact
    sensor's is ``y`` itself."""
    if not kind.noisy or noise is None:
        return y
    out = [y[i] + noise[i] for i in range(len(y))]
    if kind.quantised:
        out = [quantise(out[i], p.quantum[i]) for i in range(len(y))]
    return out


def quantise(x, delta):
    """Q_delta(x) = delta round(x / delta) (delta = 0: x). Its derivative is taken as 1
    (straight through: round's is 0 almost everywhere, which would hide the reading's
    dependence on q from the gain tuner's gradient and the trial-level laws' J)."""
    return _straight_through()(x, delta)


def _round_to(x, delta):
    return jnp.where(delta > 0, delta * jnp.round(x / jnp.where(delta > 0, delta, 1.0)), x)


@functools.cache
def _straight_through():
    """:func:`_round_to` with the identity as its derivative, built at the first call: an
    object built when jilc is imported moves the heap that XLA later places the
    engine's buffers in, and the speed of a large one-device batch depends on where
    they fall."""
    f = jax.custom_jvp(_round_to)
    f.defjvp(lambda primals, tangents: (f(*primals), tangents[0]))
    return f
