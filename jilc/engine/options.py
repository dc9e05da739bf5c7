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
    beta: float | np.ndarray = _batch(1.0, "the gradient law's step size beta >= 0, scalar or (B,)")
    weight_q: float | np.ndarray = _batch(1.0, "the norm-optimal law's weight on ||e_{k+1}||^2, > 0, scalar or (B,)")
    weight_r: float | np.ndarray = _batch(1e-6, "the norm-optimal law's weight on ||u_{k+1} - u_k||^2, > 0, scalar or (B,)")
    cg_tol: float = _batch(1e-10, "the norm-optimal law's conjugate-gradient relative residual, > 0")
    cg_maxiter: int = _batch(200, "the norm-optimal law's most conjugate-gradient steps")
    law_params: dict | None = _batch(None, "registered laws' own per-run parameters, by law name")
    # --- the real arm (docs/robust.md) ---
    torque_limit: float | np.ndarray | None = _batch(None, "per-joint |tau| limit [N m] on u + u_fb, (n,) or (B, n); None: none")
    torque_rate_limit: float | np.ndarray | None = _batch(
        None, "per-joint |d tau / dt| limit [N m / s] on the applied torque, (n,) or (B, n); None: none")
    sensor: str = _batch("exact", "exact (the state) or encoder (positions + noise, quantised)")
    sensor_sigma: float | np.ndarray = _batch(0.0, "the encoder's noise std [rad], scalar, (n,) or (B, n)")
    sensor_quantum: float | np.ndarray = _batch(0.0, "the encoder's resolution [rad] (0: none), scalar, (n,) or (B, n)")
    derivative: str = _batch("savgol", "the update's q', q'' from encoder samples: central, savgol, lowpass")
    savgol_window: int = _batch(21, "the Savitzky-Golay window [samples], odd")
    savgol_order: int = _batch(3, "the Savitzky-Golay degree, >= 2")
    derivative_cutoff: float | np.ndarray | None = _batch(None, "the lowpass derivative's cutoff [Hz], scalar or (B,)")
    seed: int | np.ndarray = _batch(0, "each run's random seed, an integer or (B,)")
    eta_amplitude_sigma: float | np.ndarray = _batch(0.0, "relative std of eta's amplitude per trial, scalar or (B,)")
    noise_torque_sigma: float | np.ndarray = _batch(0.0, "the band-limited noise torque's std [N m], (n,) or (B, n)")
    noise_torque_cutoff: float | np.ndarray | None = _batch(None, "the noise torque's band [Hz], scalar or (B,)")
    initial_error_sigma: float | np.ndarray = _batch(0.0, "std of q_k(0) - q_d(0) per trial [rad], (n,) or (B, n)")
    control_period: float | None = _batch(None, "a digital controller's period [s], a multiple of dt; None: continuous (3.1)")
    input_delay: int | np.ndarray = _batch(0, "the digital controller's input delay [control samples], int or (B,)")
    velocity_cutoff: float | np.ndarray | None = _batch(None, "the encoder velocity estimate's low-pass [Hz]; None: none")
    # --- a plant of its own (docs/your-robot.md) ---
    plant: object | None = _batch(None, "the true robot's dynamics: None (robot's), a PLANTS name or kind (MjxPlant)")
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
