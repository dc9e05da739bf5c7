"""The state a trial carries from sample to sample, and how it is packed.

A trial's carry is a :class:`Carry` of (B,) arrays, one per run. The scan carries
it packed as one stacked array per dtype (:class:`Packing`): every leaf of the
pytree, in its flattening order, is a row of the float or of the int array. The
rows are found from the pytree's own structure (one field table, built from an
example carry), so adding or reordering a field cannot misplace a row.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Status", "Excursion", "Carry", "TrialStats", "Packing"]


class Status:
    """A run's state within a trial: one int32 code per run (as diffrax's RESULTS)."""

    ALIVE = 0  # integrating and learning
    CUT = 1  # the stop rule stopped the trial at j*
    DIVERGED = 2  # non-finite, or beyond the divergence guard without a cut
    FINISHED = 3  # not in this trial: its ILC run is over (frozen from sample 0)


class Excursion(NamedTuple):
    """How far a trial left a safe region: the worst sample so far (B runs)."""

    excess: jax.Array  # (B,) largest distance outside [rad] (0 if never outside)
    samples: jax.Array  # (B,) int32 measured samples outside
    joint: jax.Array  # (B,) int32 joint of the worst sample (0-based), -1 if never outside


class Carry(NamedTuple):
    """The scan carry of a trial (B runs, n joints)."""

    q: tuple  # n x (B,) sampled position q_j [rad]
    qd: tuple  # n x (B,) sampled velocity q'_j [rad/s]
    max_abs: tuple  # n x (B,) max |e_i| over the measured samples so far
    norm_max: jax.Array  # (B,) max ||e||_2 over the measured samples so far
    q_rec: tuple  # n x (B,) last measured output (what a trajectory records)
    status: jax.Array  # (B,) int32 Status code
    j_star: jax.Array  # (B,) int32 first violating sample, N + 1 if none
    stop_joint: jax.Array  # (B,) int32 joint that cut the trial (0-based), -1 if none
    cylinder: Excursion  # outside the BEA hypercylinder ||e|| >= eps
    box: Excursion  # outside the CO box
    saturated: jax.Array | None = None  # (B,) int32 measured samples with a command beyond its limit
    hold: object = None  # a digital controller's state (components/timing.py Hold), else None
    tau: tuple | None = None  # n x (B,) the torque applied at the last sample (a rate-limited actuator)

    @property
    def alive(self) -> jax.Array:
        return self.status == Status.ALIVE


class TrialStats(NamedTuple):
    """What a trial reports per run."""

    j_star: jax.Array  # (B,) int32, N+1 if not cut
    stop_joint: jax.Array  # (B,) int32, -1 if not cut
    max_abs_error: jax.Array  # (n, B) max over measured samples of |e_i|
    error_norm_max: jax.Array  # (B,) max over measured samples of ||e||_2
    diverged: jax.Array  # (B,) bool
    cylinder: Excursion  # worst excursion outside the eps-hypercylinder
    box: Excursion  # worst excursion outside the CO box
    saturated: jax.Array | None = None  # (B,) int32 measured samples saturated (0 without limits)
    cg_residual: jax.Array | None = None  # (B,) the norm-optimal update's CG relative residual (NaN: other laws)


class Packing(NamedTuple):
    """The field table of a carry: its pytree structure and, per leaf, the group it is
    packed into (0: the floats, 1: the ints) and its row there.

    The sample's multi-output fusions write the carry's leaves and one stack per dtype
    puts them back (separate leaves cost one copy kernel each per sample).
    """

    treedef: object  # jax.tree_util.PyTreeDef of the carry
    rows: tuple  # per leaf (group, row)

    @classmethod
    def of(cls, example) -> "Packing":
        """The table of ``example`` (any carry of the same structure and dtypes)."""
        leaves, treedef = jax.tree_util.tree_flatten(example)
        counts, rows = [0, 0], []
        for leaf in leaves:
            group = 0 if jnp.issubdtype(leaf.dtype, jnp.floating) else 1
            rows.append((group, counts[group]))
            counts[group] += 1
        return cls(treedef, tuple(rows))

    def pack(self, carry) -> tuple:
        """(floats, ints): the leaves of ``carry`` stacked per group, in table order."""
        leaves = jax.tree_util.tree_leaves(carry)
        groups = ([], [])
        for (group, _), leaf in zip(self.rows, leaves):
            groups[group].append(leaf)
        return tuple(jnp.stack(g) for g in groups)

    def unpack(self, packed):
        """The carry whose leaves are the rows of ``packed``."""
        return jax.tree_util.tree_unflatten(self.treedef, [packed[g][r] for g, r in self.rows])
