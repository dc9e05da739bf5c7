"""jilc's own simulated arm as an external plant: trials on demand, in-process or over a pipe.

:class:`SimulatedArm` runs one trial of the engine's closed loop (the plant (2.1),
the exact sensor, the feedback (3.1), the disturbance (3.7);
``engine/closed_loop.py``, the one RK4) under a given u_k, stopping where a monitor
(:func:`jilc.stepwise.monitor_function`) flags a sample, and returns the measured
:class:`~jilc.stepwise.trials.Trial` (positions, and the exact sensor's velocities
and accelerations). :func:`serve` runs such arms in a process of their own that
answers trial requests on a ``multiprocessing`` pipe, as a robot's controller would:
the learner sends u_k, the plant sends back a trial. It is the plant side of the
equality of the step-wise API with ``run_ilc`` (tests/test_stepwise.py), and a dry
run in simulation before hardware (docs/your-robot.md).

The plant's program, the learner's update and the engine's trial are three compiled
programs that evaluate the same operations: equal to the last bit where each
operation is rounded on its own. XLA's CPU backend contracts a product and a sum
into one fused multiply-add (one rounding instead of two) wherever its fusions put
them side by side, and these differ between programs; :func:`exact_flags` gives the
``XLA_FLAGS`` that rule FMA instructions out (``--xla_cpu_max_isa=AVX``: x86-64
without FMA3). The option is read when a process's CPU backend starts, so every
process of the comparison (learner, plant, ``run_ilc``) sets it before its first
JAX operation.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import prepare
from ..engine.closed_loop import advance, models, stage
from ..engine.components import laws
from ..engine.components.sensor import measure
from ..engine.signals import signals, stage_signals
from ..engine.thresholds import UNROLL_SUBSTEPS
from .trials import Trial

__all__ = ["SimulatedArm", "serve", "EXACT_XLA_FLAGS", "exact_flags"]

# XLA's CPU target capped below FMA3: no fused multiply-add, every product rounded
# (the arithmetic of a program then depends only on its operations, not its fusions)
EXACT_XLA_FLAGS = "--xla_cpu_max_isa=AVX"


def exact_flags(xla_flags: str = "") -> str:
    """``xla_flags`` with :data:`EXACT_XLA_FLAGS` added (replacing any other
    ``--xla_cpu_max_isa``): for the ``XLA_FLAGS`` of a process before it starts JAX."""
    kept = [f for f in xla_flags.split() if not f.startswith("--xla_cpu_max_isa")]
    return " ".join(kept + [EXACT_XLA_FLAGS])


@functools.partial(jax.jit, static_argnums=0)
def _trial(st, monitor, p, u):
    """The closed loop's samples 0..N under u (N+1, n), each step as trial.sample takes
    it; the state freezes from the first sample ``monitor`` flags. Returns (y, y', y''
    of every sample, the flagged sample or N + 1)."""
    m = models(st, p)
    n = st.n

    def body(c, xs):
        j, u_row = xs
        q, qd, stop = c
        u_j = [u_row[i][None] for i in range(n)]
        t = j.astype(st.dtype) * st.dt_eff
        sig = stage_signals(st, t, min(st.substeps, UNROLL_SUBSTEPS))
        y, yd, _ = measure(st.plant, p.plant.disturbance, sig[0], list(q), list(qd))
        norm_e = jnp.sqrt(sum((sig[0][0][i] - y[i]) ** 2 for i in range(n)))
        x = stage(st, p, m, u_j, sig[0], list(q), list(qd), keep_Ahat=laws.needs_Ahat(st.laws), extra=norm_e,
                  ahead=0.5 * (st.dt_eff / st.substeps))
        flag = (stop > st.N) & monitor(j, jnp.concatenate(y))
        stop = jnp.where(flag, j, stop)
        q_new, qd_new = advance(st, p, m, u_j, sig, list(q), list(qd), x.qdd, t, x.ahead)
        run = stop > st.N
        q = tuple(jnp.where(run, q_new[i], q[i]) for i in range(n))
        qd = tuple(jnp.where(run, qd_new[i], qd[i]) for i in range(n))
        return (q, qd, stop), jnp.stack([jnp.concatenate(y), jnp.concatenate(yd), jnp.concatenate(x.ydd)])

    q_d0, qd_d0 = signals(st, jnp.asarray(0.0, st.dtype))[:2]  # x(0) = x_d(0) (3.4), as trial.initial_carry
    c0 = (tuple(jnp.broadcast_to(q_d0[i], (1,)) for i in range(n)),
          tuple(jnp.broadcast_to(qd_d0[i], (1,)) for i in range(n)), jnp.asarray(st.N + 1))
    (_, _, stop), rows = jax.lax.scan(body, c0, (jnp.arange(st.N + 1, dtype=jnp.int32), u))
    return rows[:, 0], rows[:, 1], rows[:, 2], stop


class SimulatedArm:
    """The engine's closed loop for one run as a plant that runs trials on demand.

    Args:
      robot, estimate, gains: the true robot, the controller's estimate (Ahat of
        (3.1)) and the run's gains (Kp, Kv are used).
      **options: the batch options of :func:`jilc.run_ilc` for the plant: dt, T,
        substeps, reference, disturbance, disturbance_scale, disturbance_placement.
    """

    def __init__(self, robot, estimate, gains, **options):
        with jax.enable_x64(True):
            self.batch = prepare(robot, estimate, gains, "ilc", **options)

    def run(self, u, monitor) -> Trial:
        """One trial under u_k (N + 1, n), stopped at the first sample ``monitor`` (a pure
        ``(j, y_j) -> bool``: :func:`jilc.stepwise.monitor_function`) flags."""
        st = self.batch.st
        with jax.enable_x64(True):
            y, yd, ydd, stop = (np.asarray(x) for x in _trial(st, monitor, self.batch.p, jnp.asarray(u, st.dtype)))
        stop = int(stop)
        m = st.N + 1 if stop > st.N else stop + 1
        t = np.arange(m) * st.dt_eff
        return Trial(t=t, q=y[:m], qd=yd[:m], qdd=ydd[:m], stop=None if stop > st.N else stop)


def serve(conn, runs: list) -> None:
    """Answer trial requests on ``conn`` (a ``multiprocessing`` connection) until "close".

    ``runs`` is a list of (arm kwargs, learner kwargs): run r's plant is
    ``SimulatedArm(**arm kwargs)``, its monitor that of ``jilc.stepwise.init(**learner
    kwargs)`` (the robot's controller builds the check from the same configuration).
    A request is ("trial", r, u_k) and its answer the :class:`Trial` (an exception
    is answered as ("error", its one-line message)).
    """
    from .learner import init, monitor_function

    arms = {}
    while True:
        msg = conn.recv()
        if msg[0] == "close":
            conn.close()
            return
        try:
            _, r, u = msg
            if r not in arms:
                arm_kw, learner_kw = runs[r]
                arms[r] = (SimulatedArm(**arm_kw), monitor_function(init(**learner_kw)))
            arm, check = arms[r]
            conn.send(arm.run(u, check))
        except Exception as exc:  # noqa: BLE001  the learner's side reports it
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
