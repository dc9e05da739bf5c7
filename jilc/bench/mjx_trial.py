"""python -m jilc.bench.mjx_trial: one batched trial of the paper arm on MJX against jilc's trial.

MJX (``mujoco.mjx``, pure JAX) runs a batch of B trials in one vmapped, jitted call:
the calibrated arm compiled by MuJoCo from jilc's URDF writer, the feedback (3.1)
with the estimate's inertia (jilc's generic chain) applied as joint torques at every
MJX step, ``mjx.step`` (its RK4) integrating. The same batch runs as jilc's own
trials in ``run_ilc`` (plain ILC, no disturbance, the closed form). It prints one
line per case: compile time and seconds per trial of the batch (timing only; the
dynamics themselves are checked in tests/test_mujoco.py). Needs ``.[mujoco]``.

    python -m jilc.bench.mjx_trial [--batch 16] [--dt 0.01] [--substeps 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m jilc.bench.mjx_trial")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--dt", type=float, default=1e-2)
    ap.add_argument("--substeps", type=int, default=1)
    ap.add_argument("--trials", type=int, default=3)
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    import jilc
    from jilc.model import dynamics as dyn
    from jilc.model.paper_signals import desired
    from jilc.stepwise import mujoco as jm

    jax.config.update("jax_enable_x64", True)
    robot, est, _ = jilc.calibrated_model()
    g = jilc.paper_gains("set1")
    T, S, B = 2 * np.pi, a.substeps, a.batch
    N = int(round(T / a.dt))
    dte = T / N
    model = jm.model_of_robot(robot)
    model.opt.timestep = dte / S
    mx = mjx.put_model(model)
    Kp, Kv = jnp.asarray(g.Kp), jnp.asarray(g.Kv)

    def trial(u):
        q0, qd0, _ = desired(jnp.zeros(()))
        d0 = mjx.make_data(mx).replace(qpos=q0, qvel=qd0)

        def sample(d, xs):
            j, uj = xs

            def sub(d, s):
                q_d, qd_d, qdd_d = desired((j * S + s) * (dte / S))
                fb = dyn.mass_matrix(est, d.qpos) @ (qdd_d + Kv @ (qd_d - d.qvel) + Kp @ (q_d - d.qpos))  # (3.1)
                return mjx.step(mx, d.replace(qfrc_applied=uj + fb)), None

            y = d.qpos
            d, _ = jax.lax.scan(sub, d, jnp.arange(S))
            return d, y

        return jax.lax.scan(sample, d0, (jnp.arange(N + 1), u))[1]

    f = jax.jit(jax.vmap(trial))
    u = jnp.zeros((B, N + 1, 3))
    t0 = time.perf_counter()
    jax.block_until_ready(f(u))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(a.trials):
        jax.block_until_ready(f(u))
    mjx_s = (time.perf_counter() - t0) / a.trials
    print(f"mjx          batch {B} dt {a.dt:g} substeps {S}: first call {compile_s:.1f} s, {mjx_s:.4f} s per trial, "
          f"{B * N / mjx_s:.3g} trial-steps/s")
    gains = jilc.stack_gains([g] * B)
    opts = dict(dt=a.dt, substeps=S, disturbance_scale=0.0, mu=1e-12)
    t0 = time.perf_counter()
    jilc.run_ilc(robot, est, gains, "ilc", max_iterations=1, **opts)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jilc.run_ilc(robot, est, gains, "ilc", max_iterations=a.trials, **opts)
    jilc_s = (time.perf_counter() - t0) / a.trials
    print(f"jilc (closed form) batch {B} dt {a.dt:g} substeps {S}: first call {first:.1f} s, {jilc_s:.4f} s per trial, "
          f"{B * N / jilc_s:.3g} trial-steps/s")


if __name__ == "__main__":
    main()
