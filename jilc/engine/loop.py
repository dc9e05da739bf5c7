"""``run_ilc``: a batch of ILC runs, from its options to its result.

:func:`run_ilc` checks the batch (:func:`jilc.engine.batch.prepare`), asks the planner
for the executor that runs it (:func:`jilc.engine.planner.plan`), runs that from
u_0 = 0 or a checkpoint (:class:`jilc.engine.state.LoopState`), and assembles the
:class:`~jilc.engine.result.IlcResult`. Its options and their defaults are those of
:class:`jilc.engine.options.RunOptions`, written there once.
"""

from __future__ import annotations

import dataclasses
import time

import jax

from ..model.robot import Robot
from .batch import prepare
from .components.laws import reports_residual
from .executors import Context
from .gains import Gains
from .options import RunOptions, with_options
from .planner import plan
from .result import IlcResult
from .state import LoopState, final_result

__all__ = ["run_ilc"]


def run_ilc(robot: Robot, estimate: Robot, gains: Gains, algorithm, **options) -> IlcResult:
    """Run a batch of ILC runs (BEA, CO or unconstrained) until each meets the goal.

    The semantics are those of docs/model.md (sections 4-6). JAX's 64-bit mode is
    switched on for the duration of the call (``jax.enable_x64``), whatever the
    process's setting; nothing global is changed. The options (every keyword after
    ``algorithm``) and their defaults are the fields of
    :class:`jilc.engine.options.RunOptions`; an unknown one is a TypeError.

    Args:
      robot: the true robot (A, n).
      estimate: the estimated robot (Ahat: the feedback (3.1) and L of (3.2)).
      gains: :class:`Gains`; any field may carry a leading batch axis.
      algorithm: "bea", "co" or "ilc", or a sequence of them (one per run).
      dt: sample step; N = round(T / dt), the effective step is T / N.
      substeps: RK4 steps per sample interval.
      max_iterations: the most trials per run.
      eps: BEA radius, scalar or (B,).
      mu: accuracy goal on max_j |e_i(t_j)|, scalar or (B,).
      bounds: CO box (Q_min, Q_max), each (n,) or (B, n); default max_t |q_d,i| + margin
        with ``co_margin`` (default each run's eps;
        docs/model.md#2-assumptions-where-the-paper-is-silent).
      co_margin: the default box's margin, scalar or (B,); only without ``bounds``.
      disturbance_scale: factor >= 0 on eta of (3.7), scalar or (B,).
      T: trial duration [s].
      divergence_guard: a run whose |q_i| or |q'_i| exceeds this (or turns
        non-finite) is stopped and reported diverged.
      save_trajectories: if > 0, keep every trial's sampled positions every this
        many samples (``IlcResult.traj``, for figures of the learning); 0 keeps the
        last trial's only.
      progress: optional ``callback(k, info)`` after every iteration, with ``info`` a
        dict of plain values (``finished``, ``total``, ``worst_error``).
      checkpoint: optional ``callback(state)`` after every iteration, with ``state``
        a dict of NumPy arrays (:meth:`jilc.engine.state.LoopState.to_dict`); saving
        it lets an interrupted run resume. A callback with a ``due(k)`` method is
        called only after the calls ``k`` for which it returns True (the state, u's
        host copy included, is built only then).
      resume_from: such a state; the run continues at iteration ``next_k`` and
        ends with exactly the results of an uninterrupted run.
      devices: how many devices the batch axis is sharded over (or, in a run queue,
        how many workers run runs at once); default all of them for batches of at
        least ``jilc.engine.thresholds.SHARD_BATCH`` runs and for a run queue
        (:func:`jilc.engine.planner.shards`).
      reference, disturbance: functions of time returning (q_d, q'_d, q''_d) and eta,
        each of shape (..., n).
      disturbance_placement: where eta enters, "torque" (added to u), "acceleration"
        (the torque A(q) eta) or "output" (the measured y = q + eta); one name or one
        per run.
      dtype: "float64" (default) or "float32", the precision of the simulation and
        of u on device (results come back as float64 arrays).
      law: the learning law, "model_based" ((3.2) with ``gains.Lp``, ``gains.Lv``),
        "pd" (Arimoto's u_k + Gamma_p e + Gamma_d e'), "gradient", "norm_optimal" or a
        registered law's name (or object); one or one per run (docs/laws.md).
      gamma_p, gamma_d: the pd law's gain matrices on e = q_d - y and e' = q'_d - y',
        (n, n) or (B, n, n), entries finite and >= 0; None: zeros (P-type: no
        gamma_d; D-type: no gamma_p).
      q_cutoff: the Q filter's cutoff [Hz] in (0, 1/(2 dt_eff)), scalar or (B,) with
        None for a run without it: u_{k+1} = Q(u_k + step), a zero-phase Butterworth
        low-pass over the whole grid after the trial; None (default): no filter.
      q_order: the Q filter's Butterworth order, 1 or 2 (default).
      beta: the gradient law's step size (u_k + beta J^T e), >= 0, scalar or (B,).
      weight_q, weight_r: the norm-optimal law's weights on ||e_{k+1}||^2 and
        ||u_{k+1} - u_k||^2, > 0, scalar or (B,).
      cg_tol: the relative residual, > 0, at which the norm-optimal law's conjugate
        gradients stop (or after ``cg_maxiter`` steps).
      cg_maxiter: the most conjugate-gradient steps, >= 1.
      law_params: registered laws' own per-run parameters, ``{law name: value}``
        (:meth:`jilc.engine.components.LearningLaw.params` reads each value).
      torque_rate_limit: per-joint limits [N m / s] on the rate of the applied torque
        (each sample's torque within r_i dt of the previous sample's; inf: none), (n,)
        or (B, n); None: none (docs/robust.md).
      torque_limit: per-joint limits [N m] on the command u + u_fb, (n,) or (B, n),
        inf where unlimited; None (default): an ideal actuator (docs/robust.md).
      sensor: "exact" (default, the simulation's state) or "encoder" (positions
        only, with Gaussian noise and quantisation; the update's rates from the
        trial's measured samples).
      sensor_sigma, sensor_quantum: the encoder's noise std and resolution [rad],
        scalar, (n,) or (B, n) (0: none).
      derivative, savgol_window, savgol_order, derivative_cutoff: the encoder
        update's q', q'': "central", "savgol" (a Savitzky-Golay fit of that window
        and degree) or "lowpass" (a zero-phase Butterworth at that cutoff [Hz]).
      seed: each run's integer seed, scalar or (B,): its draws are fold_in(key, k).
      eta_amplitude_sigma, noise_torque_sigma, noise_torque_cutoff, initial_error_sigma: per
        trial, eta's relative amplitude std, a band-limited noise torque's std [N m]
        and band [Hz], the std of q_k(0) - q_d(0) [rad].
      control_period, input_delay, velocity_cutoff: a digital controller: (3.1)
        every control_period seconds (a multiple of dt_eff), held, applied
        input_delay control samples late; an encoder's velocity low-pass [Hz].
      plant: the true robot's dynamics: None (default) the rigid-body model of
        ``robot``; or a plant kind, or its name in
        :data:`jilc.engine.components.plant.PLANTS`, that computes q'' itself
        (:class:`jilc.engine.components.mjx_plant.MjxPlant`: MuJoCo's forward dynamics
        in MJX at every RK4 stage; docs/your-robot.md). ``robot`` then gives only n.
      memory_budget: bytes (or "4G") the run may use, instead of what is measured
        (default ``$JILC_MEMORY_BUDGET``, else the free memory; see
        :mod:`jilc.engine.memory`). A batch that does not fit runs as a sequence of
        sub-batches with the results of one call
        (:mod:`jilc.engine.executors.subbatches`).
      pipeline: consecutive trials run as one compiled call, each one sample behind
        the previous (``engine/pipeline.py``; the results are the same); default
        :func:`jilc.engine.planner.pipeline_width` (small batches without a
        checkpoint callback). With
        P > 1 a checkpoint is taken after each call of P trials, progress after
        every trial.
      schedule: "lockstep" (one compiled program for the whole batch, its runs'
        iterations together) or "queue" (each run its own loop, a worker per device
        taking runs from a queue: :mod:`jilc.engine.executors.runqueue`; the results
        are the same, to rounding) or "stream" (a lockstep batch whose runs that
        stopped leave their lanes to pending runs between iterations:
        :mod:`jilc.engine.executors.streaming`; the results are the same, bit for
        bit); default :func:`jilc.engine.planner.schedule` (the queue for a few runs
        per device on several CPU devices) and :func:`jilc.engine.planner.streams`
        (a stream from ``STREAM_BATCH`` runs). A batch larger than memory runs in
        sub-batches, in lockstep.

    Returns:
      :class:`IlcResult`.
    """
    opts = RunOptions.of("run_ilc", options)
    with jax.enable_x64(True):
        return _run(robot, estimate, gains, algorithm, opts)


run_ilc.__signature__ = with_options(run_ilc)


def _run(robot, estimate, gains, algorithm, options: RunOptions) -> IlcResult:
    start = time.perf_counter()
    batch = prepare(robot, estimate, gains, algorithm, **options.batch_args())
    executor = plan(batch, options)
    ctx = Context.of(batch, options, start)
    st, B = batch.st, len(batch.algorithms)
    shape = (B, st.N, st.n, ctx.K, 0 if ctx.traj_idx is None else len(ctx.traj_idx))
    state = LoopState.initial(*shape) if options.resume_from is None else LoopState.from_dict(
        options.resume_from, *shape)
    if not st.actuator.limits:  # no time saturated to record (the result's saturated_time is None)
        state = state._replace(saturated=None)
    if not reports_residual(st.laws):  # no norm-optimal run: no CG residual to record (result's cg_residual None)
        state = state._replace(cg_residual=None)
    out = executor.run(batch, state, ctx)
    result = final_result(batch, out.state, out.u, out.q, ctx.traj_idx, start)
    if out.usage is not None:
        lanes = dict(out.usage._asdict(), utilisation=out.usage.utilisation, cut_share=out.usage.cut_share)
        result = dataclasses.replace(result, lanes=lanes)
    return result
