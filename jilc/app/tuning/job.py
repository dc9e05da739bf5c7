"""One tuning into a directory: the tuner, the optional grid, the engine's verdict, the files.

Files (each written atomically; ``tuning.json`` last, marking a finished tuning):

* ``tuned.yaml``: the tuned gains as a preset of the config group ``gains``: copy it
  to ``conf/gains/<name>.yaml`` and ``python -m jilc gains=<name>`` runs it against
  the compared sets as it is;
* ``tuning.csv``: the verdict, one row per gain set x algorithm (iterations on the
  nominal robot, mean and max over the other true robots, engine trials);
* ``tuning.json``: the settings, the tuned gains, each start's objective history and
  engine counts, the grid's best points, the verdict and the engine trials each
  method used.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, config_error
from ..experiment import build_experiment
from ...engine.gains import GAIN_FIELDS, Gains
from ...engine.loop import run_ilc
from ...results.atomic import atomic_write_text
from ...results.rows import write_csv
from ...tune.run import (MEASUREMENT_KEYS, CheckSettings, TuneSettings, engine_table, mass_factors, trials_of,
                         tune_gains)
from ...tune.surrogate import SurrogateSettings

__all__ = ["settings_of", "run_tuning", "preset_yaml", "format_verdict", "round_gains", "grid_best"]


def settings_of(tune: dict) -> tuple:
    """(TuneSettings, CheckSettings, start, digits) of a plain ``tune`` config node; checked
    (every error names its key)."""
    t = dict(tune)
    sur = SurrogateSettings(**t.pop("surrogate"))
    check = CheckSettings(**t.pop("check"))
    start, digits = t.pop("start"), t.pop("digits")
    t["mass_range"] = tuple(t["mass_range"]) if isinstance(t["mass_range"], (list, tuple)) else t["mass_range"]
    settings = TuneSettings(**t, surrogate=sur)
    settings.check()
    check.check()
    if not (isinstance(digits, int) and 1 <= digits <= 17):
        raise ValueError(f"tune.digits: must be an integer in 1..17, got {digits!r}")
    return settings, check, start, digits


def round_gains(g: Gains, digits: int) -> Gains:
    """Each entry of ``g`` to ``digits`` significant digits."""
    def r(x):
        x = np.asarray(x, np.float64)
        out = np.zeros_like(x)
        nz = x != 0
        mag = np.floor(np.log10(np.abs(x[nz])))
        out[nz] = np.round(x[nz] / 10 ** (mag - digits + 1)) * 10 ** (mag - digits + 1)
        return out
    return Gains(*[r(m) for m in g])


def _diag(g: Gains) -> dict:
    return {f: [float(f"{v:.12g}") for v in np.diag(np.asarray(getattr(g, f)))] for f in GAIN_FIELDS}


def _named_gains(exp, names) -> dict:
    """name -> the (n, n) Gains of that label in an Experiment (scales applied)."""
    out = {}
    for name in names:
        b = exp.gain_sets.index(name)
        out[name] = Gains(*[np.asarray(m[b]) for m in exp.gains])
    return out


def grid_best(exp, res) -> dict:
    """Per algorithm of an in-process grid: its best point (fewest iterations among the
    converged runs, then fewest cut trials, then the lowest final error) and its trials."""
    out = {}
    algos = np.asarray(exp.algorithms)
    final = res.max_abs_error[np.arange(len(algos)), res.iterations].max(axis=-1)
    for a in dict.fromkeys(exp.algorithms):
        idx = np.flatnonzero((algos == a) & res.converged)
        mine = algos == a
        trials = int(np.sum(res.iterations[mine] + 1))
        if not len(idx):
            out[a] = dict(label=None, iterations=None, trials=trials, runs=int(mine.sum()))
            continue
        b = int(idx[np.lexsort((final[idx], res.cut_trials[idx], res.iterations[idx]))[0]])
        out[a] = dict(label=exp.gain_sets[b], iterations=int(res.iterations[b]), cut_trials=int(res.cut_trials[b]),
                      run=b, gains=Gains(*[np.asarray(m[b]) for m in exp.gains]), trials=trials,
                      runs=int(mine.sum()))
    return out


def preset_yaml(gains: Gains, name: str, compare: list, note: str) -> str:
    """The tuned gains as a preset of the config group ``gains`` (package _global_: it also
    selects ``gain_sets``, so that ``python -m jilc gains=<name>`` runs it as it is)."""
    d = _diag(gains)
    lines = ["# @package _global_", *[f"# {x}" for x in note.splitlines()],
             f"#   python -m jilc gains={name}      runs gain sets {', '.join(compare + [name])} x the algorithms",
             "gains:", "  sets:", f"    {name}:"]
    lines += [f"      {f}: [{', '.join(repr(v) for v in d[f])}]" for f in GAIN_FIELDS]
    lines.append(f"gain_sets: [{', '.join(dict.fromkeys(compare + [name]))}]")
    return "\n".join(lines) + "\n"


def format_verdict(rows: list, robots: int) -> str:
    head = (f"{'gain set':<12} {'algorithm':<9} {'nominal':>7} {'cuts':>4}  "
            f"{f'{robots} robots mean':>15} {'max':>4}  {'all conv':>8}  check trials")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['set']:<12} {r['algorithm']:<9} {r['nominal']:>7} {r['nominal_cuts']:>4}  "
                     f"{r['mean']:>15.2f} {r['max']:>4}  {'yes' if r['converged_all'] else 'no':>8}  "
                     f"{r['trials']}")
    return "\n".join(lines)


def _progress(stream=sys.stderr):
    t0 = time.perf_counter()

    def show(step, value):
        stream.write(f"\rstep {step:>3}: objective {' '.join(f'{v:8.3f}' for v in value)}  "
                     f"({time.perf_counter() - t0:.0f} s)   ")
        stream.flush()
    return show


def run_tuning(cfg: dict, outdir) -> dict:
    """Run the tuning of ``cfg`` (plain: the main job's keys plus ``tune``) into ``outdir``."""
    outdir = Path(outdir)
    t0 = time.perf_counter()
    try:
        settings, check, start, digits = settings_of(cfg["tune"])
    except TypeError as err:
        raise ConfigError(f"tune: {err}") from None
    main = {k: v for k, v in cfg.items() if k not in ("tune", "hydra")}
    compare = list(main.get("gain_sets", ["set3"]))
    base = {**main, "gain_sets": list(dict.fromkeys([start] + compare)),
            "grid": {**main.get("grid", {}), "enabled": False}}
    try:
        exp = build_experiment(base)
    except ConfigError as err:
        if start not in (cfg.get("gains", {}).get("sets") or {}) and "gain_sets" in str(err):
            raise ConfigError(f"tune.start: unknown gain set {start!r}") from None
        raise
    algorithms = list(dict.fromkeys(exp.algorithms))
    sets = _named_gains(exp, dict.fromkeys([start] + compare))
    kwargs = dict(exp.kwargs)
    n = exp.robot.n
    check_factors = mass_factors(check.robots, settings.mass_range, check.seed, n, nominal_first=False) \
        if check.robots else np.zeros((0, n))
    grid = None
    if main.get("grid", {}).get("enabled"):  # the main job's in-process grid, as `python -m jilc grid=...`
        gexp = build_experiment(main)
        gt = time.perf_counter()
        gres = run_ilc(gexp.robot, gexp.estimate, gexp.gains, list(gexp.algorithms), **gexp.kwargs)
        grid = dict(best=grid_best(gexp, gres), trials=trials_of(gres), runs=gexp.batch,
                    seconds=time.perf_counter() - gt)
    progress = _progress() if cfg.get("output", {}).get("progress", True) else None
    try:
        res = tune_gains(exp.robot, exp.estimate, sets[start], algorithms, settings, progress=progress, **kwargs)
    except ValueError as err:  # the engine's argument names -> config keys; tune.* keys as they are
        raise (err if str(err).startswith("tune") else config_error(err)) from None
    if progress is not None:
        sys.stderr.write("\n")
    tuned = round_gains(res.gains, digits)

    table_sets = {name: sets[name] for name in compare}
    if grid is not None:
        for a, b in grid["best"].items():
            if b["label"] is not None:
                table_sets[f"grid_{a}"] = (b["gains"], [a])
    table_sets["tuned"] = tuned
    verdict = engine_table(exp.robot, exp.estimate, table_sets, algorithms, check_factors, **kwargs)
    search = {name: 0 for name in compare}
    search["tuned"] = res.engine_trials
    for r in verdict.rows:
        method = "grid" if r["set"].startswith("grid_") else r["set"]
        if method == "grid":
            r["search_trials"] = grid["best"][r["algorithm"]]["trials"]
        else:
            r["search_trials"] = search[method] if method != "tuned" else res.engine_trials
        r["method_trials"] = r["search_trials"] + r["trials"]
    methods = {name: dict(search_trials=0, check_trials=sum(r["trials"] for r in verdict.rows if r["set"] == name))
               for name in compare}
    if grid is not None:
        methods["grid"] = dict(search_trials=grid["trials"],
                               check_trials=sum(r["trials"] for r in verdict.rows if r["set"].startswith("grid_")))
    methods["tuned"] = dict(search_trials=res.engine_trials,
                            check_trials=sum(r["trials"] for r in verdict.rows if r["set"] == "tuned"),
                            surrogate_trials=res.surrogate_trials)
    for m in methods.values():
        m["total_trials"] = m["search_trials"] + m["check_trials"]

    outdir.mkdir(parents=True, exist_ok=True)
    s = settings.surrogate
    note = (f"Gains tuned by `python -m jilc.tune` from {start} for {', '.join(algorithms)}: {settings.steps} Adam "
            f"steps, {settings.starts} starts,\n{settings.robots} true robots (link masses x "
            f"U{list(settings.mass_range)}), surrogate dt = {s.dt:g}, K = {s.iterations}; "
            f"verdict of the engine at dt = {kwargs['dt']:g}\nin tuning.json (docs/tuning.json for the committed set).")
    atomic_write_text(outdir / "tuned.yaml", preset_yaml(tuned, "tuned", compare, note))
    write_csv(outdir / "tuning.csv", [{k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()}
                                      for r in verdict.rows])
    summary = dict(
        start=start, algorithms=algorithms, tuned=_diag(tuned), chosen_start=res.start,
        starts=[dict(gains=_diag(g), best_objective=float(res.best_objective[i]),
                     engine_iterations=res.engine_iterations[i].tolist(),
                     engine_converged=res.engine_converged[i].tolist()) for i, g in enumerate(res.start_gains)],
        objective=[[None if not math.isfinite(v) else float(v) for v in row] for row in res.objective],
        grid=None if grid is None else dict(
            runs=grid["runs"], trials=grid["trials"], seconds=grid["seconds"],
            best={a: {k: (_diag(v) if k == "gains" else v) for k, v in b.items()} for a, b in grid["best"].items()}),
        verdict=verdict.rows, check_robots=verdict.robots.tolist(), methods=methods,
        engine=dict(dt=kwargs["dt"], substeps=kwargs["substeps"], eps=kwargs["eps"], mu=kwargs["mu"],
                    max_iterations=kwargs["max_iterations"], disturbance_scale=kwargs["disturbance_scale"],
                    disturbance_placement=kwargs["disturbance_placement"], co_margin=kwargs["co_margin"],
                    bounds=kwargs["bounds"]),
        surrogate=dict(measurement={k: kwargs[k] for k in MEASUREMENT_KEYS if k in kwargs}),  # what it measured with
        seconds=dict(tuner=res.seconds, compile=res.compile_seconds, total=time.perf_counter() - t0),
        config=cfg,
    )
    atomic_write_text(outdir / "tuning.json", json.dumps(summary, indent=1, default=_jsonable))
    print(format_verdict(verdict.rows, len(verdict.robots)))
    print("engine trials per method: " + ", ".join(f"{k} {v['total_trials']} ({v['search_trials']} search + "
                                                    f"{v['check_trials']} check)" for k, v in methods.items()))
    print(f"tuned from start {res.start}: " + ", ".join(f"{f}={v}" for f, v in _diag(tuned).items()))
    print(f"{res.seconds:.0f} s tuning ({res.compile_seconds:.0f} s compile); preset {outdir / 'tuned.yaml'}")
    return summary


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)
