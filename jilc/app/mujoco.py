"""``python -m jilc.stepwise``: the main job's runs learned step by step on a MuJoCo model.

It composes the main config (conf/config.yaml; e.g. ``+experiment=mujoco_ur5``), loads the URDF of ``robot`` into
MuJoCo (:func:`jilc.stepwise.mujoco.load_model`; robot=paper: the project's paper arm
URDF), and runs every run of the job (algorithm x gain set) as trials on MuJoCo, each
followed by :func:`jilc.stepwise.update` (:func:`jilc.stepwise.mujoco.learn`), until
the goal or ``ilc.max_iterations``; ``sim.substeps`` is the number of MuJoCo steps (RK4,
the controller's updates of u_fb) per sample. It prints one line per run and writes
``mujoco.json`` (iterations, converged, cut trials, the last trial's error maxima,
wall time) into the run directory. The MuJoCo plant has no disturbance. Exit status
2 and one line naming the key for a bad value.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .cli import tool_task

__all__ = ["run_mujoco", "main", "cli"]

# The learner's options among the experiment's run_ilc keywords (the rest are the plant's).
LEARNER_KEYS = ("dt", "T", "eps", "mu", "bounds", "co_margin", "reference", "law", "gamma_p", "gamma_d",
                "q_cutoff", "q_order", "divergence_guard")


def _urdf(cfg: dict):
    from ..model import urdf

    r = cfg["robot"]
    if r["kind"] == "paper":
        return urdf.PAPER_ARM_URDF
    return Path(r["path"]) if r.get("path") else urdf.example_robot_urdf(r["name"])


def run_mujoco(cfg: dict, outdir) -> dict:
    """One job's runs on MuJoCo from a config dict into ``outdir``; returns the report."""
    from ..engine.gains import Gains
    from ..results.atomic import atomic_write_text
    from ..stepwise import init
    from ..stepwise.mujoco import MujocoArm, learn, load_model
    from .errors import ConfigError, config_error
    from .experiment import build_experiment

    exp = build_experiment(cfg)
    kw = exp.kwargs
    model = load_model(_urdf(cfg), gravity=exp.robot.gravity)
    if model.nv != exp.robot.n:
        raise ConfigError(f"robot.tip: the MuJoCo model of the URDF has {model.nv} joints, the chain {exp.robot.n} "
                          "(the whole arm is learned on MuJoCo)")
    runs = []
    start = time.perf_counter()
    for b, (algorithm, label) in enumerate(zip(exp.algorithms, exp.gain_sets)):
        gains = Gains(*(np.asarray(g)[b] for g in exp.gains))
        options = {k: kw[k] for k in LEARNER_KEYS if k in kw}
        if options.get("bounds") is not None:
            options["bounds"] = tuple(np.asarray(x)[b] if np.ndim(x) == 2 else x for x in options["bounds"])
        for k in ("eps", "mu", "co_margin"):
            if np.ndim(options.get(k)) == 1:
                options[k] = options[k][b]
        if not isinstance(options.get("law", ""), str):
            options["law"] = options["law"][b]
        try:
            learner = init(exp.estimate, gains, algorithm, **options)
            arm = MujocoArm(model, exp.estimate, gains, substeps=kw["substeps"], dt=kw["dt"], T=kw["T"],
                            reference=kw["reference"])
        except ValueError as err:
            raise config_error(err) from None
        t0 = time.perf_counter()
        learner, reports = learn(arm, learner, kw["max_iterations"])
        runs.append(dict(algorithm=algorithm, gain_set=label, iterations=learner.k - 1,
                         converged=bool(learner.converged), diverged=bool(learner.diverged),
                         cut_trials=int(sum(r.cut for r in reports)),
                         final_max_abs_error=[float(x) for x in reports[-1].max_abs_error],
                         wall_time=time.perf_counter() - t0))
        r = runs[-1]
        print(f"{b:3d}  {algorithm:<5} {label:<10} iterations {r['iterations']:3d}"
              f"{'' if r['converged'] else ' (not converged)'}  cut {r['cut_trials']:3d}  {r['wall_time']:.1f} s")
    report = dict(robot=str(cfg["robot"].get("name") or cfg["robot"]["kind"]), n=exp.robot.n, dt=float(kw["dt"]),
                  substeps=int(kw["substeps"]), integrator="RK4", mu=float(np.max(kw["mu"])),
                  runs=runs, wall_time=time.perf_counter() - start)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(outdir / "mujoco.json", json.dumps(report, indent=1))
    return report


main = tool_task(run_mujoco, lambda outdir: "rerun the same command to run it again")  # the Hydra task function


def cli(argv=None) -> None:
    """``python -m jilc.stepwise [overrides]``: conf/config.yaml's job on MuJoCo."""
    from .cli import hydra_app

    hydra_app("config", main, argv)
