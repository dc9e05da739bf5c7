"""``python -m jilc.identify``: the main job's batch, switched to the estimate identified
from its first ``identify.trials`` trials (docs/model.md#11-identification-of-the-learning-operator).

It composes the main config (conf/config.yaml: robot, estimate, gains, algorithms,
disturbance, sim, ilc) with the keys ``identify.*`` added to its schema here, runs the
batch without and with the switch (:func:`run_with_identification`), prints rho and the
iteration counts, and writes ``identification.json`` and the estimate as a preset of the
estimate group, ``identified.yaml``, into the run directory (and, with
``identify.preset=NAME``, as ``conf/estimate/NAME.yaml``, which ``python -m jilc
estimate=NAME`` runs). Exit status 2 and one line naming the key for a bad value.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from ..cli import tool_task
from ..schema import SCHEMA, Config

__all__ = ["IdentifyConf", "main", "cli", "preset_yaml"]


@dataclass
class IdentifyConf:
    trials: int = 2  # m: identify from trials 0..m-1 of every run, switch from trial m on
    repetitive: bool = True  # eliminate a torque common to the samples of one time t_j (the disturbance)
    friction: bool = False  # also fit viscous and coulomb friction
    noise: float = 0.0  # [N m] std of Gaussian noise on the measured torques
    acceleration_noise: float = 0.0  # [rad/s^2] std of Gaussian noise on the measured q''
    seed: int = 0  # of the noise
    preset: Optional[str] = None  # also write conf/estimate/<preset>.yaml


@dataclass
class IdentifyConfig(Config):
    identify: IdentifyConf = field(default_factory=IdentifyConf)


# identify()/run_with_identification() argument -> config key
KEYS = {"trials": "identify.trials", "samples": "identify.trials", "noise": "identify.noise",
        "acceleration_noise": "identify.acceleration_noise"}


def preset_yaml(estimate, header: str) -> str:
    """The estimate's per-link parameters as a preset of the estimate config group."""
    def num(x) -> str:
        return repr(float(x))

    rows = [f"# {line}" for line in header.splitlines()]
    rows += ["masses: [" + ", ".join(num(m) for m in estimate.masses) + "]",
             "coms:"] + ["  - [" + ", ".join(num(x) for x in c) + "]" for c in estimate.coms]
    rows += ["inertias:"] + ["  - [" + ", ".join("[" + ", ".join(num(x) for x in row) + "]" for row in inertia) + "]"
                             for inertia in estimate.inertias]
    return "\n".join(rows) + "\n"


def _report(res, labels) -> dict:
    w, s = res.without, res.switched
    ident = res.identification
    return dict(trials=res.trials, projected=ident.projected, rho_before=res.rho_before, rho_after=res.rho_after,
                rank=ident.rank, structural_rank=ident.structural_rank, samples=ident.samples,
                residual_rms=ident.residual_rms,
                runs=[dict(algorithm=a, gain_set=g, iterations_without=int(w.iterations[b]),
                           converged_without=bool(w.converged[b]), iterations_switched=int(s.iterations[b]),
                           converged_switched=bool(s.converged[b]))
                      for b, (a, g) in enumerate(zip(w.algorithm, labels))])


def _format(report: dict) -> str:
    lines = [f"identified from trials 0..{report['trials'] - 1}: {report['samples']} samples, rank "
             f"{report['rank']} of {report['structural_rank']} identifiable, residual rms "
             f"{report['residual_rms']:.3g} N m",
             f"rho before {report['rho_before']:.4f}, after {report['rho_after']:.4g}",
             "run  algorithm gain set   iters without  iters switched"]
    for b, r in enumerate(report["runs"]):
        fmt = lambda k, c: f"{r[k]}" + ("" if r[c] else " (not conv.)")  # noqa: E731
        lines.append(f"{b:3d}  {r['algorithm']:<9} {r['gain_set']:<10} {fmt('iterations_without', 'converged_without'):>13}"
                     f"  {fmt('iterations_switched', 'converged_switched'):>14}")
    return "\n".join(lines)


def run_identification(cfg: dict, outdir) -> dict:
    """One identification job from a config dict into ``outdir``; returns the report."""
    from ..errors import ConfigError, argument_name, config_error
    from ..experiment import build_experiment
    from ..paths import CONFIG_DIR
    from ...results.atomic import atomic_write_text
    from ...identify.switch import run_with_identification

    outdir = Path(outdir)
    ident = cfg.get("identify", {})
    exp = build_experiment({k: v for k, v in cfg.items() if k != "identify"})
    defaults = IdentifyConf()
    opts = {k: ident.get(k, getattr(defaults, k)) for k in ("trials", "repetitive", "friction", "noise", "acceleration_noise",
                                                           "seed", "preset")}
    # identify.seed draws the identification's noise; the arm's own draws (arm.seed) are
    # not part of an identification job (its runs use the ideal arm's options only)
    kwargs = {k: v for k, v in exp.kwargs.items() if k != "seed"}
    try:
        res = run_with_identification(exp.robot, exp.estimate, exp.gains, list(exp.algorithms),
                                      trials=opts["trials"], repetitive=opts["repetitive"], friction=opts["friction"], noise=opts["noise"],
                                      acceleration_noise=opts["acceleration_noise"], seed=opts["seed"],
                                      rho=bool(cfg.get("output", {}).get("rho", True)), **kwargs)
    except ValueError as err:
        name = argument_name(err)
        if name in KEYS:
            raise ConfigError(f"{KEYS[name]}: {str(err)[len(name) + 2:]}") from None
        raise config_error(err) from None
    report = _report(res, exp.gain_sets)
    outdir.mkdir(parents=True, exist_ok=True)
    header = (f"The estimate identified by `python -m jilc.identify` from trials 0..{res.trials - 1}\n"
              f"(docs/model.md#11-identification-of-the-learning-operator): rho {res.rho_before:.4f} -> "
              f"{res.rho_after:.4g}.\nRun it: python -m jilc estimate=<this file's name>")
    text = preset_yaml(res.identification.estimate, header)
    atomic_write_text(outdir / "identified.yaml", text)
    if opts["preset"]:
        atomic_write_text(CONFIG_DIR / "estimate" / f"{opts['preset']}.yaml", text)
    atomic_write_text(outdir / "identification.json", json.dumps(report, indent=1))
    print(_format(report))
    return report


main = tool_task(run_identification, lambda outdir: "rerun the same command to identify again")  # the Hydra task function


def cli(argv=None) -> None:
    """``python -m jilc.identify [overrides]``: conf/config.yaml with ``identify.*``."""
    from hydra.core.config_store import ConfigStore

    from ..cli import hydra_app

    ConfigStore.instance().store(name=SCHEMA, node=IdentifyConfig)  # this process's schema: + identify.*
    hydra_app("config", main, argv)
