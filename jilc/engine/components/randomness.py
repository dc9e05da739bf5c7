"""Reproducible randomness: every random draw of a trial from the run's key.

Each run has a key (its seed, a per-run leaf: ``Params.key``, (2, B) uint32). Trial k
of run b draws from fold_in(key_b, k), one stream per quantity (the sensor's noise,
the noise torque, the initial-state error, eta's amplitude), each a
``jax.random.normal`` of a shape fixed by the run itself (N + 1 samples x n joints for
the per-sample draws). A run's draws therefore depend on its seed, its trial index
and its own shape only: they are the same alone, in a batch, in a sub-batch or
resumed from a checkpoint. The draws of a trial are made before its scan
(:func:`draw`) and the scan reads sample j's row.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import q_filter

__all__ = ["STREAMS", "Draws", "SampleDraw", "keys", "draw", "sample_rows", "with_amplitude"]

STREAMS = dict(noise=0, torque=1, initial=2, amplitude=3)  # fold_in(trial key, stream)


class Draws(NamedTuple):
    """A trial's draws for every run (batch axis last); None where the batch has none."""

    noise: tuple | None  # n arrays (samples, B): the sensor's n_j
    torque: tuple | None  # n arrays (samples, B): the noise torque w(t_j)
    initial: tuple | None  # n x (B,): delta_k
    amplitude: jax.Array | None  # (B,): 1 + sigma_a xi_k


class SampleDraw(NamedTuple):
    """Sample j's rows of :class:`Draws` (n x (B,) each, or None)."""

    noise: list | None
    torque: list | None


def keys(seed: np.ndarray) -> jax.Array:
    """(2, B) uint32 keys of the per-run integer seeds (B,) (``jax.random.PRNGKey``)."""
    return jnp.asarray(np.stack([np.asarray(jax.random.PRNGKey(int(s))) for s in seed], axis=-1), jnp.uint32)


def _normal(trial_keys, stream: int, shape, dtype):
    """(B, *shape) standard normals of stream ``stream`` of each run's trial key."""
    return jax.vmap(lambda k: jax.random.normal(jax.random.fold_in(k, stream), shape, dtype))(trial_keys)


def _per_sample(st, z, sigma) -> tuple:
    """n arrays (samples, B): sigma_i z[:, :, i] padded to the device's samples."""
    return tuple(jnp.pad(sigma[i] * z[:, :, i].T, ((0, st.samples - st.N - 1), (0, 0))) for i in range(st.n))


def draw(st, p, trial) -> Draws:
    """The draws of trial ``trial`` ((B,) int, each run's trial index) of every run."""
    trial_keys = jax.vmap(jax.random.fold_in)(p.key.T, trial.astype(jnp.uint32))  # (B, 2)
    dt = st.dtype
    noise = torque = initial = amplitude = None
    if st.sensor.noisy:
        noise = _per_sample(st, _normal(trial_keys, STREAMS["noise"], (st.N + 1, st.n), dt), p.sensor.sigma)
    v, pv = st.variation, p.variation
    if v.torque:
        # white noise over three trial lengths, the middle one kept: the filter's start-up
        # transients stay outside the trial (the run's own shape: the same alone or in a batch)
        M = st.N + 1
        z = jnp.moveaxis(_normal(trial_keys, STREAMS["torque"], (3 * M, st.n), dt), 0, -1)  # (3M, n, B)
        z = q_filter.filtfilt(2, pv.torque_lowpass, z)[M: 2 * M] * pv.torque_gain  # unit variance in its band
        torque = _per_sample(st, jnp.moveaxis(z, -1, 0), pv.torque)
    if v.initial:
        z = _normal(trial_keys, STREAMS["initial"], (st.n,), dt)
        initial = tuple(pv.initial[i] * z[:, i] for i in range(st.n))
    if v.amplitude:
        amplitude = 1.0 + pv.amplitude * _normal(trial_keys, STREAMS["amplitude"], (), dt)
    return Draws(noise, torque, initial, amplitude)


def sample_rows(draws: Draws | None) -> SampleDraw | None:
    """The per-sample part of ``draws`` (what the trial's scan slices), or None."""
    if draws is None or (draws.noise is None and draws.torque is None):
        return None
    return SampleDraw(draws.noise, draws.torque)


def with_amplitude(p, draws: Draws | None):
    """``p`` with this trial's amplitude of eta (scale_k = scale (1 + sigma_a xi_k))."""
    if draws is None or draws.amplitude is None:
        return p
    d = p.plant.disturbance
    return p._replace(plant=p.plant._replace(disturbance=d._replace(scale=d.scale * draws.amplitude)))
