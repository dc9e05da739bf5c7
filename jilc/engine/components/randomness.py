"""Reproducible randomness: every random draw of a trial from the run's key.

Each run has a key (its seed, a per-run leaf: ``Params.key``, (2, B) uint32). Trial k
of run b draws from fold_in(key_b, k), one stream per quantity (the sensor's noise,
the noise torque, the initial-state error, eta's amplitude): the stream's key is
fold_in(fold_in(key_b, k), stream) (``jax.random``). The per-trial draws (the
initial-state error, the amplitude) are ``jax.random.normal`` of that key. The
per-sample ones (n normals at every sample: the sensor's noise, the noise torque's
white noise) are counter-based (:func:`sample_normals`): sample j, joint i of the
stream is a function of the stream's key and (j, i) alone. With c = (j // 2) n + i,
the hashes of 2c and 2c + 1 keyed by the stream's two words (two rounds of Wellons'
``lowbias32`` integer hash) give two 32-bit uniforms u1 in (0, 1], u2 in [0, 1), and
the Box-Muller pair sqrt(-2 ln u1) (cos 2 pi u2, sin 2 pi u2) is samples 2m and
2m + 1 (m = j // 2), the logarithm and the cosine and sine (from one range
reduction) in arithmetic that XLA vectorises (:func:`jilc.model._linalg.log`,
:func:`jilc.model._linalg.sincos`). It is written in the batch's layout (samples,
n, B), so no transpose follows it, and costs a hash and half a logarithm, square
root, cosine and sine per normal (threefry's normal: twenty rounds per 64 bits and
an erfinv; docs/robust.md#throughput). A run's draws therefore depend on its seed, its trial
index and the sample and joint only: they are the same alone, in a batch, in a
sub-batch or resumed from a checkpoint. The draws of a trial are made before its
scan (:func:`draw`), except the sensor's noise in the engine's trial
(``in_scan=True``): each chunk of the scan draws its own samples' rows
(:func:`sample_block`), the same numbers without a trial-long array.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...model import _linalg as la
from . import q_filter

__all__ = ["STREAMS", "Draws", "SampleDraw", "keys", "stream_keys", "sample_normals", "draw", "sample_rows",
           "sample_block", "with_amplitude"]

STREAMS = dict(noise=0, torque=1, initial=2, amplitude=3)  # fold_in(trial key, stream)


class Draws(NamedTuple):
    """A trial's draws for every run (batch axis last); None where the batch has none."""

    noise: tuple | None  # n arrays (samples, B): the sensor's n_j
    torque: tuple | None  # n arrays (samples, B): the noise torque w(t_j)
    initial: tuple | None  # n x (B,): delta_k
    amplitude: jax.Array | None  # (B,): 1 + sigma_a xi_k
    noise_keys: jax.Array | None = None  # (B, 2): the sensor noise's stream keys, drawn in the scan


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


def stream_keys(trial_keys, stream: int) -> jax.Array:
    """(B, 2) uint32: fold_in(trial key, stream) of each run."""
    return jax.vmap(lambda k: jax.random.fold_in(k, stream))(trial_keys).astype(jnp.uint32)


def _lowbias32(x):
    """Wellons' lowbias32 integer hash (uint32 -> uint32, a bijection)."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def sample_normals(skeys, rows: int, n: int, dtype, start=0) -> jax.Array:
    """(rows, n, B) standard normals of the stream keys ``skeys`` (B, 2): entry (j, i, b)
    is sample start + j of the stream, which depends on skeys[b], start + j and i only
    (see the module doc); ``start`` (even, may be traced) the first sample."""
    pairs = (rows + 1) // 2
    first = jnp.asarray(start, jnp.uint32) // jnp.uint32(2)  # the first pair
    c = ((first + jnp.arange(pairs, dtype=jnp.uint32))[:, None] * jnp.uint32(n)
         + jnp.arange(n, dtype=jnp.uint32)[None, :])[:, :, None]  # (pairs, n, 1) the pair's counter
    k0, k1 = skeys[:, 0], skeys[:, 1]
    h = lambda x: _lowbias32(_lowbias32(x ^ k0) + k1)  # noqa: E731  (pairs, n, B)
    scale = 2.0 ** -32
    u1 = (h(c * jnp.uint32(2)).astype(dtype) + 1.0) * scale  # (0, 1]
    u2 = h(c * jnp.uint32(2) + jnp.uint32(1)).astype(dtype) * scale  # [0, 1)
    r = jnp.sqrt(-2.0 * la.log(u1))  # la.log vectorises (XLA's float64 log is a libm call per element)
    cos, sin = la.sincos((2.0 * jnp.pi) * u2)  # one range reduction for both (XLA's are per element)
    # one fusion of the pair (stacked directly, each sample would compute its pair again)
    z = jnp.stack(la.tie((r * cos, r * sin)), axis=1)  # (pairs, 2, n, B): samples 2m, 2m + 1
    return z.reshape(2 * pairs, n, -1)[:rows]


def _per_sample(st, z, sigma) -> tuple:
    """n arrays (rows, B): sigma_i z[:, i] of z (rows, n, B), at most the trial's samples."""
    return tuple(sigma[i] * z[: st.samples, i] for i in range(st.n))


def draw(st, p, trial, in_scan: bool = False) -> Draws:
    """The draws of trial ``trial`` ((B,) int, each run's trial index) of every run; with
    ``in_scan`` (and chunks of an even number of samples) the sensor's noise is left to
    the scan's chunks (``noise_keys``, :func:`sample_block`)."""
    trial_keys = jax.vmap(jax.random.fold_in)(p.key.T, trial.astype(jnp.uint32))  # (B, 2)
    dt = st.dtype
    noise = torque = initial = amplitude = noise_keys = None
    if st.sensor.noisy and in_scan and st.chunk % 2 == 0:
        noise_keys = stream_keys(trial_keys, STREAMS["noise"])
    elif st.sensor.noisy:
        z = sample_normals(stream_keys(trial_keys, STREAMS["noise"]), st.samples, st.n, dt)
        noise = _per_sample(st, z, p.sensor.sigma)
    v, pv = st.variation, p.variation
    if v.torque:
        # white noise over three trial lengths, the middle one kept: the filter's start-up
        # transients stay outside the trial (the run's own shape: the same alone or in a batch)
        M = st.N + 1
        z = sample_normals(stream_keys(trial_keys, STREAMS["torque"]), 3 * M, st.n, dt)  # (3M, n, B)
        z = q_filter.filtfilt(2, pv.torque_lowpass, z)[M: 2 * M] * pv.torque_gain  # unit variance in its band
        z = jnp.pad(z, ((0, st.samples - M), (0, 0), (0, 0)))
        torque = _per_sample(st, z, pv.torque)
    if v.initial:
        z = _normal(trial_keys, STREAMS["initial"], (st.n,), dt)
        initial = tuple(pv.initial[i] * z[:, i] for i in range(st.n))
    if v.amplitude:
        amplitude = 1.0 + pv.amplitude * _normal(trial_keys, STREAMS["amplitude"], (), dt)
    return Draws(noise, torque, initial, amplitude, noise_keys)


def sample_rows(draws: Draws | None) -> SampleDraw | None:
    """The per-sample part of ``draws`` drawn before the scan (what it slices), or None."""
    if draws is None or (draws.noise is None and draws.torque is None):
        return None
    return SampleDraw(draws.noise, draws.torque)


def sample_block(st, p, draws: Draws | None, start, C: int) -> SampleDraw | None:
    """Samples start .. start + C - 1 of the per-sample draws (n arrays (C, B) each), or
    None without any: the sensor's noise drawn here from ``noise_keys`` or sliced, the
    noise torque sliced."""
    if draws is None or (draws.noise is None and draws.torque is None and draws.noise_keys is None):
        return None
    cut = lambda xs: None if xs is None else tuple(jax.lax.dynamic_slice_in_dim(x, start, C) for x in xs)  # noqa: E731
    if draws.noise_keys is None:
        return SampleDraw(cut(draws.noise), cut(draws.torque))
    z = sample_normals(draws.noise_keys, C, st.n, st.dtype, start=start)
    return SampleDraw(_per_sample(st, z, p.sensor.sigma), cut(draws.torque))


def with_amplitude(p, draws: Draws | None):
    """``p`` with this trial's amplitude of eta (scale_k = scale (1 + sigma_a xi_k))."""
    if draws is None or draws.amplitude is None:
        return p
    d = p.plant.disturbance
    return p._replace(plant=p.plant._replace(disturbance=d._replace(scale=d.scale * draws.amplitude)))
