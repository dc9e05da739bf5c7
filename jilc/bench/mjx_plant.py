"""``python -m jilc.bench --mjx``: the MJX plant inside run_ilc's trial against jilc's own plants.

Three rows on the same batch (the calibrated paper arm, gain sets 1-3 cycled, plain
ILC with the acceleration disturbance, no trial cut): the closed-form paper arm
(``model/closed_form.py``, the engine's default for this arm), the generic chain
(``model/dynamics.py``: the same arm through the chain's kinematics, Jacobians and
RNEA) and the MJX plant (``components/mjx_plant.py``: MuJoCo's forward dynamics of the
arm compiled from jilc's URDF writer, in JAX). Each row compiles the engine's
lockstep iteration (``engine/iteration.py``, one trial and its update per call, on
one device) and times ``--repeat`` calls from u = 0; it reports the best call's
trial-steps per second (B (N + 1) / seconds) and the compile time. Timing only: the
trials' equality is tests/test_mjx.py's. Needs ``.[mujoco]``.

    python -m jilc.bench --mjx --batch 16 --dt 1e-2 --json | tail -1 > docs/results/bench_mjx.json
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time

import numpy as np

ROWS = ("closed_form", "generic_chain", "mjx")  # the plants of the rows, in order


def _batch(B: int, dt: float, plant: str):
    import jilc
    from jilc.engine.batch import prepare
    from jilc.engine.components.mjx_plant import MjxPlant
    from jilc.stepwise.mujoco import model_of_robot

    robot, estimate, kw = jilc.calibrated_model()
    gains = jilc.stack_gains([jilc.paper_gains(("set1", "set2", "set3")[b % 3]) for b in range(B)])
    opts = dict(dt=dt, eps=1e3, co_margin=1e3, disturbance_placement=kw["disturbance_placement"],
                disturbance_scale=kw["disturbance_scale"])
    if plant == "mjx":
        opts["plant"] = MjxPlant.of(model_of_robot(robot))
    batch = prepare(robot, estimate, gains, "ilc", **opts)
    if plant == "generic_chain":  # the same arm without its closed form
        batch = dataclasses.replace(batch, st=dataclasses.replace(
            batch.st, plant=dataclasses.replace(batch.st.plant, closed_form=False)))
    return batch


def bench_row(plant: str, B: int, dt: float, repeat: int) -> dict:
    """One row: the lockstep iteration of B runs on ``plant`` (one of :data:`ROWS`)."""
    import jax
    import jax.numpy as jnp

    from jilc.engine.iteration import batched_iteration

    with jax.enable_x64(True):
        batch = _batch(B, dt, plant)
        st, p = batch.st, batch.p
        active = jnp.ones((B,), bool)
        fresh = lambda: tuple(jnp.zeros((st.samples, B), st.dtype) for _ in range(st.n))  # noqa: E731
        t0 = time.perf_counter()
        compiled = batched_iteration.lower(st, p, fresh(), active, False).compile()
        compile_s = time.perf_counter() - t0
        best = float("inf")
        for _ in range(repeat):
            u = fresh()
            jax.block_until_ready(u)
            t0 = time.perf_counter()
            out = compiled(p, u, active, False)
            jax.block_until_ready(out)
            best = min(best, time.perf_counter() - t0)
            if int(np.sum(np.asarray(out[1].j_star) != st.N + 1)):
                raise RuntimeError(f"bench: a trial of the {plant} row was cut; the count would be wrong")
    return dict(plant=plant, batch=B, n=st.n, dt=dt, samples=st.N + 1, s_per_trial=best,
                trial_steps_per_s=B * (st.N + 1) / best, compile_s=compile_s, repeat=repeat)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jilc.bench --mjx")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--dt", type=float, default=1e-2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rows", nargs="*", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    load_before = os.getloadavg()
    rows = []
    for plant in a.rows:
        row = bench_row(plant, a.batch, a.dt, a.repeat)
        rows.append(row)
        print(f"{plant:14s} B={a.batch} dt={a.dt:g}: {row['trial_steps_per_s']:.3e} trial-steps/s, "
              f"{row['s_per_trial']:.3f} s per trial, compile {row['compile_s']:.1f} s", file=sys.stderr)
    out = dict(rows=rows, command="python -m jilc.bench --mjx " + " ".join(argv if argv is not None else sys.argv[1:]),
               machine=f"{platform.machine()}, {os.cpu_count()} CPUs, {jax.devices()[0].platform}",
               load_before=list(load_before), load_after=list(os.getloadavg()),
               date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
