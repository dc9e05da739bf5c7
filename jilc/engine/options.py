"""Every option of a run and its default, once: :class:`RunOptions`.

:func:`jilc.run_ilc` takes these as keywords (its signature is built from the fields,
:func:`with_options`), :func:`jilc.engine.batch.prepare` checks the batch's options
(:meth:`RunOptions.batch_args`), and :func:`jilc.engine.planner.plan` the loop's.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Callable, Sequence

import numpy as np

from ..model.paper_signals import desired as paper_desired
from ..model.paper_signals import disturbance as paper_disturbance

__all__ = ["RunOptions", "SCHEDULES", "with_options"]

SCHEDULES = ("lockstep", "queue", "stream")  # the values of ``schedule`` besides None


def _batch(default, doc: str):
    """An option of the batch (:func:`jilc.engine.batch.prepare` takes it), its
    default and a one-line ``doc``."""
    return dataclasses.field(default=default, metadata={"doc": doc, "batch": True})


def _loop(default, doc: str):
    """An option of the loop (the planner and the executors), its default and a one-line ``doc``."""
    return dataclasses.field(default=default, metadata={"doc": doc, "batch": False})


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """The options of :func:`jilc.run_ilc` (its Args describe each one in full)."""

    dt: float = _batch(1e-3, "sample step; N = round(T / dt), the effective step is T / N")
    substeps: int = _batch(1, "RK4 steps per sample interval")
    max_iterations: int = _loop(100, "the most trials per run")
    eps: float | np.ndarray = _batch(0.3, "BEA radius, scalar or (B,)")
    mu: float | np.ndarray = _batch(0.005, "accuracy goal on max_j |e_i(t_j)|, scalar or (B,)")
    bounds: tuple | None = _batch(None, "CO box (Q_min, Q_max), each (n,) or (B, n); None: the default box")
    disturbance_scale: float | np.ndarray = _batch(1.0, "factor >= 0 on eta of (3.7), scalar or (B,)")
    T: float = _batch(2.0 * math.pi, "trial duration [s]")
    divergence_guard: float | np.ndarray = _batch(1e4, "|q_i| or |q'_i| above this stops a run as diverged")
    save_trajectories: int = _loop(0, "keep every trial's positions every this many samples (0: none)")
    progress: Callable | None = _loop(None, "callback(k, info) after every trial")
    checkpoint: Callable | None = _loop(None, "callback(state) after every call, a dict of NumPy arrays")
    resume_from: dict | None = _loop(None, "a checkpoint's state to continue from")
    devices: int | None = _loop(None, "devices to shard over, or run-queue workers; None: the planner's choice")
    reference: Callable = _batch(paper_desired, "(q_d, q'_d, q''_d) of time, each (..., n)")
    disturbance: Callable = _batch(paper_disturbance, "eta of time, (..., n)")
    disturbance_placement: str | Sequence[str] = _batch("torque", "where eta enters: torque, acceleration, output")
    co_margin: float | np.ndarray | None = _batch(None, "the default box's margin, scalar or (B,); None: eps")
    dtype: str = _batch("float64", "float64 or float32: the simulation's precision on device")
    law: str | Sequence[str] = _batch("model_based", "learning law: model_based (3.2) or pd, one or one per run")
    gamma_p: np.ndarray | None = _batch(None, "the pd law's Gamma_p on e, (n, n) or (B, n, n); None: zeros")
    gamma_d: np.ndarray | None = _batch(None, "the pd law's Gamma_d on e', (n, n) or (B, n, n); None: zeros")
    q_cutoff: float | Sequence | None = _batch(None, "Q filter cutoff [Hz], scalar or (B,) (None entries: off); None: off")
    q_order: int = _batch(2, "the Q filter's Butterworth order, 1 or 2")
    memory_budget: int | str | None = _loop(None, "bytes (or '4G') the run may use; None: what is measured")
    pipeline: int | None = _loop(None, "trials per compiled call; None: the planner's choice")
    schedule: str | None = _loop(None, "'lockstep', 'queue' or 'stream'; None: the planner's choice")

    @classmethod
    def of(cls, caller: str, options: dict) -> "RunOptions":
        """The options named in ``options``, the defaults for the others; an unknown
        name is a TypeError naming it, as Python's for a keyword ``caller`` lacks."""
        names = {f.name for f in dataclasses.fields(cls)}
        for key in options:
            if key not in names:
                raise TypeError(f"{caller}() got an unexpected keyword argument {key!r}")
        return cls(**options)

    @property
    def traj_every(self) -> int:
        """``save_trajectories`` as an int: every this many samples (0: none saved)."""
        return int(self.save_trajectories)

    def batch_args(self) -> dict:
        """The options :func:`jilc.engine.batch.prepare` takes, as keywords."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata["batch"]}


def with_options(fn: Callable) -> inspect.Signature:
    """``fn``'s signature with its ``**options`` replaced by every :class:`RunOptions`
    field as a keyword-only parameter with its default (for ``fn.__signature__``)."""
    sig = inspect.signature(fn)
    head = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    tail = [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=f.type)
            for f in dataclasses.fields(RunOptions)]
    return sig.replace(parameters=head + tail)
