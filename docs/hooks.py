"""mkdocs hook: the measured numbers of the pages, rendered from the committed result files.

A page never types a measured number. It writes ``{{ NAME }}`` or ``{{ NAME:FORMAT }}``,
and this hook replaces it at build time with the value at NAME in :func:`sources`, so
that a page cannot disagree with its file:

* NAME is a dotted path into one source: ``tuning.seconds.total``,
  ``paper.calibrated.runs.0.iterations``, ``bench.tables.jax`` (a whole markdown table).
  A path element that is an integer indexes a list.
* FORMAT is a Python format spec (``.2f``, ``,``), or ``e2`` for a number in the
  ``1.80e7`` style (two decimals, no exponent padding), or ``x2`` for a ratio such as
  ``1.28×``.

A name that does not resolve fails the build (an error, not a warning), and so does a
page of the site's navigation without a file.

The sources, each a committed file (``docs/results/README.md`` says how each was made):

* ``bench``: ``docs/results/bench.json``, the JSON line ``python -m jilc.bench ... --json``
  printed, and ``docs/results/bench.meta.json`` (the command, the commit, the machine);
* ``user``: ``docs/results/bench_user.json``, the JSON of ``python -m jilc.bench.user --json``
  before and after a change (``before``, ``after``) and its ``meta``;
* ``tuning``: ``docs/tuning.json``, written by ``python -m jilc.tune grid=kp_lp``;
* ``paper``: ``docs/results/paper/*.json``, the ``summary.json`` of main jobs;
* ``calibration``: ``docs/results/calibration.json`` and ``calibration_screen.json``, the
  ``calibration_ladder.json`` and ``calibration_screen.json`` of ``python -m jilc.calibrate
  ladder.enabled=true`` (the parsimony ladder, docs/calibration.md);
* ``identification``: ``docs/results/identification/*.json``, written by ``python -m jilc.identify``;
* ``stepwise``: ``docs/results/mujoco_ur5.json``, written by ``python -m jilc.stepwise +experiment=mujoco_ur5``;
* ``mjx``: ``docs/results/bench_mjx.json``, the JSON line of ``python -m jilc.bench --mjx ... --json``;
* ``robust``: ``docs/results/robust.json``, the ``summary.json`` of ``python -m jilc +experiment=robust``;
* ``laws``: ``docs/results/laws.json``, ``python -m jilc.results.laws`` of the ``summary.json`` of
  ``python -m jilc +experiment=laws``;
* ``realarm``: ``docs/results/bench_realarm.json``, ``python -m jilc.bench --real-arm`` before and after;
* ``tuning_limited``: ``docs/tuning_limited.json``, ``python -m jilc.tune grid=kp_lp`` under a torque limit and noise.

The same module adds ``notebooks/explore.ipynb`` (outside ``docs/``) to the site, where
mkdocs-jupyter renders it as a page.
"""

from __future__ import annotations

import json
import math
import re
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
NOTEBOOKS = ("notebooks/explore.ipynb",)  # rendered as pages (mkdocs-jupyter)
PLACEHOLDER = re.compile(r"\{\{\s*([\w.\-]+)(?::([^}\s]*))?\s*\}\}")

SETS = ("set1", "set2", "set3")
ALGORITHM_LABEL = {"bea": "BEA", "co": "CO", "ilc": "ILC"}


# --------------------------------------------------------------------------- formatting

def sci(x: float, digits: int = 2) -> str:
    """``1.80e7``: a mantissa with ``digits`` decimals, an exponent without padding."""
    if x == 0 or not math.isfinite(x):
        return f"{x:.{digits}f}"
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def fmt(value, spec: str | None) -> str:
    """``value`` as text under a format spec (see the module docstring)."""
    if spec is None or spec == "":
        if isinstance(value, float):
            return f"{value:g}"
        return str(value)
    m = re.fullmatch(r"([ex])(\d)", spec)
    if m:
        kind, digits = m.group(1), int(m.group(2))
        return sci(value, digits) if kind == "e" else f"{value:.{digits}f}×"
    return format(value, spec)


def table(header: list, rows: list) -> str:
    """A markdown table (cells already text)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


# --------------------------------------------------------------------------- bench

def _bench_rows(results: list, impl: str, **where) -> list:
    return [r for r in results if r["impl"] == impl and all(r.get(k) == v for k, v in where.items())]


def bench_roles(out: dict) -> dict:
    """The rows the Performance page cites, by what they show (not by batch size).

    ``small``: batch 1 (float64); ``largest``: the largest batch on every device
    (float64), ``largest_one_device`` the same batch on one device; ``float32``: the
    largest batch in float32 on the devices of ``largest``; ``variants``: the model
    variants' row and its ``folded`` twin (same batch and devices); ``single``: the one
    run at the smallest dt of the batch-1 rows. Absent rows are absent keys.
    """
    res = out["results"]
    jax64 = _bench_rows(res, "jax", dtype="float64")
    roles = {}
    main_dt = max((r["dt"] for r in jax64), default=None)
    small = [r for r in jax64 if r["batch"] == 1 and r["dt"] == main_dt]
    if small:
        roles["small"] = small[0]
    batches = [r for r in jax64 if r["dt"] == main_dt]
    if batches:
        top = max(r["batch"] for r in batches)
        largest = max((r for r in batches if r["batch"] == top), key=lambda r: r["devices"])
        roles["largest"] = largest
        one = [r for r in batches if r["batch"] == top and r["devices"] == 1]
        if one and largest["devices"] > 1:
            roles["largest_one_device"] = one[0]
            roles["sharding_gain"] = largest["trial_steps_per_s"] / one[0]["trial_steps_per_s"]
        f32 = _bench_rows(res, "jax", dtype="float32", batch=top, devices=largest["devices"], dt=main_dt)
        if f32:
            roles["float32"] = f32[0]
            roles["float32_gain"] = f32[0]["trial_steps_per_s"] / largest["trial_steps_per_s"]
    for v in _bench_rows(res, "jax-variants"):
        folded = _bench_rows(res, "jax", dtype=v["dtype"], batch=v["batch"], devices=v["devices"], dt=v["dt"])
        if folded:
            roles.update(variants=v, folded=folded[0],
                         variants_ratio=v["trial_steps_per_s"] / folded[0]["trial_steps_per_s"])
    singles = [r for r in jax64 if r["batch"] == 1 and main_dt is not None and r["dt"] < main_dt]
    if singles:
        roles["single"] = min(singles, key=lambda r: r["dt"])
    ur5 = _bench_rows(res, "jax-ur5")
    if ur5:
        roles["ur5"] = ur5[0]
    return roles


def _ratio(x) -> str:
    if x is None:
        return ""
    return f"{x:,.0f}×" if x >= 100 else f"{x:.2f}×"


def bench_tables(out: dict) -> dict:
    """The bench's rows as markdown tables: ``jax`` (jilc's rows), ``peers``, ``numpy``
    (the NumPy reference), ``paper`` (the paper table end to end)."""
    res = out["results"]
    what = {"jax": "paper arm", "jax-variants": "paper arm, model variants", "jax-ur5": "UR5 arm (n = 6)"}
    jax_rows = [r for r in res if r["impl"] in what]
    jax_rows.sort(key=lambda r: (list(what).index(r["impl"]), -r["dt"], r["batch"], r["dtype"] != "float64",
                                 r["devices"]))
    jax = table(["case", "runs", "dt", "dtype", "devices", "trials per call", "trial-steps/s", "s per iteration",
                 "compile [s]", "× Numba", "× NumPy-batch"],
                [[what[r["impl"]], f"{r['batch']:,}", f"{r['dt']:g}", r["dtype"], r["devices"], r.get("pipeline", 1),
                  sci(r["trial_steps_per_s"]), f"{r['s_per_iteration']:.3g}", f"{r['compile_s']:.1f}",
                  _ratio(r.get("ratio_numba")), _ratio(r.get("ratio_numpy_batch"))] for r in jax_rows])
    peer_rows = [r for r in res if r["impl"] in ("numba", "numpy-batch")]
    peer_rows.sort(key=lambda r: (r["impl"], -r["dt"], r["batch"]))
    peers = table(["peer", "runs", "dt", "threads", "timed on", "trial-steps/s", "s per iteration"],
                  [[r["impl"], f"{r['batch']:,}", f"{r['dt']:g}", r["threads"],
                    f"{r['samples']:,} samples" + (" (extrapolated)" if r["extrapolated"] else ""),
                    sci(r["trial_steps_per_s"]), f"{r['s_per_iteration']:.3g}"] for r in peer_rows])
    numpy = table(["runs", "dt", "trial-steps/s", "s per iteration (extrapolated)"],
                  [[f"{r['batch']:,}", f"{r['dt']:g}", sci(r["trial_steps_per_s"]), f"{r['s_per_iteration']:.3g}"]
                   for r in res if r["impl"] == "numpy"])
    paper = table(["model", "dt", "dtype", "seconds, compile included", "iterations (BEA, CO of sets 1-3)",
                   "cut trials", "converged"],
                  [["first guess (`paper_robot()`, `paper_estimate()`)", f"{t['dt']:g}", t["dtype"],
                    f"{t['seconds']:.1f}", _pairs(t["iterations"]), _pairs(t["cut_trials"]),
                    "all" if all(t["converged"]) else "not all"] for t in out.get("paper_table", [])])
    return dict(jax=jax, peers=peers, numpy=numpy, paper=paper)


def _pairs(values: list) -> str:
    """Six values in the order set1 BEA, set1 CO, ... as ``19/13, 26/20, 22/20``."""
    return ", ".join(f"{values[i]}/{values[i + 1]}" for i in range(0, len(values), 2))


def bench_source() -> dict:
    out = _read(RESULTS / "bench.json")
    meta = _read(RESULTS / "bench.meta.json")
    return dict(json=out, meta=meta, roles=bench_roles(out), tables=bench_tables(out),
                peak_rss_mb=out["peak_rss_mb"], forward_dynamics_1024_us=out["forward_dynamics_1024_s"] * 1e6)


# --------------------------------------------------------------------------- the paper

PAPER_FILES = {  # key -> the main job it is the summary.json of (docs/results/README.md)
    "calibrated": "calibrated_dt1e-3.json",
    "first_guess": "first_guess_dt1e-3.json",
    "all_algorithms": "algorithm_all_dt1e-3.json",
}


def _runs_by(summary: dict) -> dict:
    """(gain set, algorithm) -> run record."""
    return {(r["gain_set"], r["algorithm"]): r for r in summary["runs"]}


def paper_claims(summary: dict) -> list:
    """The paper's claims 1-6 (docs/model.md#8-the-papers-reported-results) on a main
    job's six paper runs, by the calibration's own scoring (``jilc.calibrate.score``;
    claim 7, which needs the runs without the disturbance, reads False)."""
    import numpy as np

    from jilc.calibrate.score import PAPER_RUNS, score

    runs = _runs_by(summary)
    records = [runs[(s, a)] for s, a in PAPER_RUNS]
    K = max(len(r["stop_joints"]) for r in records)
    joints = np.full((1, 6, K), -1)
    cut = np.zeros((1, 6, K), bool)
    for b, r in enumerate(records):
        for k, j in enumerate(r["stop_joints"]):
            if j is not None:
                joints[0, b, k], cut[0, b, k] = j, True
    iters = np.array([[r["iterations"] for r in records]])
    conv = np.array([[r["converged"] for r in records]])
    max_it = summary["config"]["ilc"]["max_iterations"]
    return [bool(c) for c in score(iters, conv, cut, joints, max_iterations=max_it).claims[0]]


def _fine_runs(calibration: dict) -> dict:
    """The default's six runs at dt = 1e-5 as the ladder recorded them (the same runs as
    ``python -m jilc sim.dt=1e-5``): (gain set, algorithm) -> iterations, cut trials."""
    from jilc.calibrate.score import PAPER_RUNS

    fine = calibration["chosen"]["best"]["fine"]
    return {run: dict(iterations=fine["iterations"][b], cut_trials=fine["cut_trials"][b])
            for b, run in enumerate(PAPER_RUNS)}


def paper_tables(s: dict, calibration: dict) -> dict:
    """The pages' tables of the main jobs' summaries (the dt = 1e-5 column: the ladder's
    record of the default, docs/results/calibration.json)."""
    by = {k: _runs_by(v) for k, v in s.items()}
    by["calibrated_fine"] = _fine_runs(calibration)
    rows = []
    dist = {k: 0 for k in ("calibrated", "calibrated_fine", "first_guess")}
    for gset, eq in zip(SETS, ("(3.8)", "(3.11)", "(3.12)")):
        for a in ("bea", "co"):
            cal, fine, first = (by[k][(gset, a)] for k in ("calibrated", "calibrated_fine", "first_guess"))
            paper = cal["paper_iterations"]
            for k, r in (("calibrated", cal), ("calibrated_fine", fine), ("first_guess", first)):
                dist[k] += abs(r["iterations"] - paper)
            rows.append([f"{ALGORITHM_LABEL[a]} set {gset[-1]}" + (f" {eq}" if a == "bea" else ""), paper,
                         f"**{cal['iterations']}** ({cal['cut_trials']} cut)", fine["iterations"],
                         f"{first['iterations']} ({first['cut_trials']} cut)"])
    rows.append(["Σ \\|jilc − paper\\|", "", f"**{dist['calibrated']}**", dist["calibrated_fine"],
                 dist["first_guess"]])
    counts = table(["run", "paper", "calibrated, dt = 1e-3", "calibrated, dt = 1e-5", "first guess, dt = 1e-3"],
                   rows)
    claims_text = [
        "1. CO needs fewer iterations than BEA for every set",
        "2. both reach μ with the disturbance on",
        "3. set 2 (higher feedback gains): fewer BEA cut trials, no more CO cut trials",
        "4. set 2 (lower learning gains) needs more iterations than set 1",
        "5. joint 3 causes most BEA terminations for sets 1 and 2, joint 2 for set 3",
        "6. set 3 (per-joint gains) needs the fewest iterations, for both",
    ]  # claim 7 needs the runs without the disturbance: docs/calibration.md
    holds = {k: paper_claims(s[k]) for k in ("calibrated", "first_guess")}
    holds["calibrated_fine"] = list(calibration["chosen"]["best"]["fine"]["claims"].values())
    word = lambda h: "holds" if h else "does not hold"  # noqa: E731
    claims = table(["claim of the paper", "calibrated, 1e-3", "calibrated, 1e-5", "first guess, 1e-3"],
                   [[c] + [word(holds[k][i]) for k in ("calibrated", "calibrated_fine", "first_guess")]
                    for i, c in enumerate(claims_text)])
    return dict(counts=counts, claims=claims, excursions=excursion_table(s["all_algorithms"]),
                distance=dist, holds=holds)


def excursion_table(summary: dict) -> str:
    """Each run's worst excursion outside the eps-hypercylinder and the CO box."""
    def ex(e, cut_only):
        if e["joint"] is None:
            return "never"
        return f"{e['excess']:.3f} rad, {_duration(e['time'])}"

    rows = []
    runs = _runs_by(summary)
    for gset in SETS:
        for a in ("bea", "co", "ilc"):
            r = runs[(gset, a)]
            rows.append([gset[-1], ALGORITHM_LABEL[a], r["iterations"], ex(r["cylinder_excursion"], a == "bea"),
                         ex(r["box_excursion"], a == "co")])
    return table(["set", "algorithm", "iterations", "outside ‖e‖ < ε: how far, how long",
                  "outside the CO box: how far, how long"], rows)


def _duration(seconds: float) -> str:
    return f"{seconds * 1e3:.0f} ms" if seconds < 0.5 else f"{seconds:.2f} s"


def console(summary: dict) -> str:
    """What ``python -m jilc`` printed for this summary: its table (the job's own
    formatter) and its last line, with the run directory as Hydra names it."""
    from jilc.app.console import format_table

    return (format_table(summary["runs"]) + f"\nrho = {summary['rho']:.4f}; wall time of the engine call "
            f"{summary['wall_time_s']:.1f} s; results in outputs/DATE/TIME")


def paper_source() -> dict:
    s = {k: _read(RESULTS / "paper" / f) for k, f in PAPER_FILES.items()}
    out = dict(s)
    out["tables"] = paper_tables(s, calibration_source())
    out["console"] = {k: console(v) for k, v in s.items()}
    cal = _runs_by(s["calibrated"])
    out["set1_final"] = {a: ", ".join(f"{x:.2e}" for x in cal[("set1", a)]["final_max_abs_error"])
                         for a in ("bea", "co")}
    return out


# --------------------------------------------------------------------------- tuning

def tuning_tables(t: dict) -> dict:
    """The verdict (iterations per method) and the tuned gains."""
    label = {"set3": "set 3", "tuned": "tuned"}
    rows = []
    for a in ("bea", "co"):
        for name in ("set3", f"grid_{a}", "tuned"):
            r = next(v for v in t["verdict"] if v["algorithm"] == a and v["set"] == name)
            method = t["methods"]["grid" if name.startswith("grid") else name]
            bold = (lambda x: f"**{x}**") if name == "tuned" else str  # noqa: E731
            rows.append([ALGORITHM_LABEL[a], label.get(name, "best grid point"), bold(r["nominal"]),
                         bold(f"{r['mean']:.2f} / {r['max']}"), bold(f"{method['total_trials']:,}"),
                         r["nominal_cuts"]])
    robots = len(t["check_robots"])
    verdict = table(["algorithm", "gain set", "nominal", f"{robots} robots ±20 %: mean / max",
                     "engine trials of the method", "nominal cut trials"], rows)
    gains = table(["", "joint 1", "joint 2", "joint 3"],
                  [[f] + [f"{x:.4g}" for x in t["tuned"][f]] for f in ("Kp", "Kv", "Lp", "Lv")])
    return dict(verdict=verdict, gains=gains)


def tuning_source() -> dict:
    t = _read(ROOT / "docs" / "tuning.json")
    cfg = t["config"]["tune"]
    starts, runs = cfg["starts"], 2 * cfg["robots"]
    derived = dict(evaluations=cfg["steps"] + 1, runs_per_evaluation=starts * runs,
                   check_robots=len(t["check_robots"]), last_objective=t["objective"][-1][0])  # start 0: set 3 itself
    return {**t, "tables": tuning_tables(t), "derived": derived, "starts": starts}


# --------------------------------------------------------------------------- calibration, identification

def claim5_stats(screens: dict) -> dict:
    """Claim 5 over every screened variant of the ladder (calibration_screen.json): how
    many hold it, whether any of them has its six counts within +-2, and the closest."""
    import numpy as np

    from jilc.calibrate.score import GOAL_TOLERANCE, PAPER_ITERATIONS

    held, within, closest = 0, 0, (None, None)
    for name, s in screens.items():
        claim5 = np.asarray(s["claims"], bool)[:, 4]
        near = np.abs(np.asarray(s["iterations"]) - PAPER_ITERATIONS).max(axis=1) <= GOAL_TOLERANCE
        held, within = held + int(claim5.sum()), within + int((claim5 & near).sum())
        if claim5.any():
            d = int(np.asarray(s["distance"])[claim5].min())
            if closest[0] is None or d < closest[0]:
                closest = (d, name)
    return dict(screened=sum(len(s["distance"]) for s in screens.values()), held=held, within=within,
                closest=closest[0], closest_family=closest[1])


def calibration_source() -> dict:
    """The parsimony ladder's record (docs/results/calibration.json) and its screen
    (calibration_screen.json): the tables of :func:`jilc.app.calibration.ladder.markdown_tables`
    and ``ranges_table``, claim 5's statistics, and the default's family record."""
    from jilc.app.calibration.ladder import markdown_tables, ranges_table

    c = _read(RESULTS / "calibration.json")
    screens = _read(RESULTS / "calibration_screen.json")
    by = {f["name"]: f for f in c["families"]}
    tables = dict(markdown_tables(c), ranges=ranges_table(screens))
    return {**c, "tables": tables, "claim5": claim5_stats(screens), "by_family": by,
            "chosen": by[c["default"]["family"]]}


IDENTIFICATION_FILES = {  # key -> (file, the row's label)
    "disturbance_off": ("disturbance_off.json", "`disturbance=off`"),
    "default": ("default.json", "(defaults: acceleration disturbance)"),
    "first_guess": ("first_guess.json", "`+experiment=first_guess` (torque disturbance)"),
}


def identification_table(reports: dict) -> str:
    rows = []
    for key, (_, label) in IDENTIFICATION_FILES.items():
        r = reports[key]
        by = {(x["gain_set"], x["algorithm"]): x for x in r["runs"]}
        cells = []
        for gset in SETS:
            for a in ("bea", "co"):
                x = by[(gset, a)]
                cells.append(f"{x['iterations_without']} → {x['iterations_switched']}"
                             + ("" if x["converged_switched"] else " (not converged)"))
        rows.append([label, f"{r['samples']:,}", f"{r['rho_before']:.4f} → {_small(r['rho_after'])}", *cells])
    return table(["command", "samples", "ρ before → after", "BEA 1", "CO 1", "BEA 2", "CO 2", "BEA 3", "CO 3"], rows)


def _small(x: float) -> str:
    return sci(x, 1) if abs(x) < 1e-3 else f"{x:.4g}"


def identification_source() -> dict:
    reports = {k: _read(RESULTS / "identification" / f) for k, (f, _) in IDENTIFICATION_FILES.items()}
    return {**reports, "table": identification_table(reports)}


# --------------------------------------------------------------------------- the step-wise API

def stepwise_source() -> dict:
    """``docs/results/mujoco_ur5.json``: the ``mujoco.json`` of ``python -m jilc.stepwise
    +experiment=mujoco_ur5``, its controller rate and its runs as a table."""
    out = _read(RESULTS / "mujoco_ur5.json")
    rows = [[ALGORITHM_LABEL[r["algorithm"]], r["gain_set"], r["iterations"], r["cut_trials"],
             "yes" if r["converged"] else "no", f"{max(r['final_max_abs_error']):.2e}", f"{r['wall_time']:.1f}"]
            for r in out["runs"]]
    return dict(mujoco_ur5=out, rate_hz=out["substeps"] / out["dt"],
                table=table(["algorithm", "gains", "iterations", "cut trials", "converged",
                             "last trial's largest error [rad]", "seconds (the first run compiles)"], rows))


MJX_LABEL = {"closed_form": "closed-form paper arm (`model/closed_form.py`)",
             "generic_chain": "generic chain (`model/dynamics.py`)",
             "mjx": "MJX plant (`components/mjx_plant.py`)"}


def mjx_source() -> dict:
    """``docs/results/bench_mjx.json``: the rows of ``python -m jilc.bench --mjx``, by plant,
    as a table, with each row's ratio to the closed form's trial-steps/s."""
    out = _read(RESULTS / "bench_mjx.json")
    rows = {r["plant"]: r for r in out["rows"]}
    base = rows["closed_form"]["trial_steps_per_s"]
    cells = [[MJX_LABEL[k], r["batch"], r["samples"], sci(r["trial_steps_per_s"]), f"{r['s_per_trial']:.3f}",
              f"{r['trial_steps_per_s'] / base:.3g}", f"{r['compile_s']:.0f}"] for k, r in rows.items()]
    return dict(json=out, rows=rows, load=f"{out['load_before'][0]:.1f}",
                table=table(["plant", "runs", "samples", "trial-steps/s", "s per trial", "of the closed form's",
                             "compile [s]"], cells))


# --------------------------------------------------------------------------- the hook

def jobs_source() -> dict:
    """``docs/results/jobs.json``: each committed job's command, wall time, peak memory,
    machine and commit, by the key its page cites."""
    return _read(RESULTS / "jobs.json")


# --------------------------------------------------------------------------- the user-level bench

USER_TARGETS = {"grid": "<= 35 s end to end", "calibration": ">= 12 variants/s", "utilisation": ">= 90 %",
                "sweep": ">= 3× the basic launcher"}


def user_rows(runs: list) -> dict:
    """{row name without ``user-``: row} of one ``python -m jilc.bench.user --json`` output."""
    return {r["row"].removeprefix("user-"): r for r in runs}


def user_table(before: dict, after: dict) -> str:
    """The user-level rows before and after, beside their targets (issue 32)."""
    def cell(rows, key, fmt_):
        value = None
        if key == "grid" and "grid" in rows:
            g = rows["grid"]
            value = f"{g['wall_s']:.0f} s (engine {g['engine_s']:.0f} s, {g['output_mb']:,.0f} MB written, " \
                    f"peak RSS {g['peak_rss_mb']:,.0f} MiB)"
        elif key == "utilisation" and "grid" in rows:
            u = rows["grid"].get("utilisation")
            value = "lockstep (not counted)" if u is None else f"{100 * u:.1f} % (cut: {100 * rows['grid']['cut_share']:.1f} %)"
        elif key == "calibration" and "calibration" in rows:
            value = f"{rows['calibration']['variants_per_s']:.1f} variants/s"
        elif key == "sweep" and "sweep" in rows:
            w = rows["sweep"]
            value = f"{w['gain']:.2f}× ({w['basic_s']:.0f} s against {w['batched_s']:.0f} s)"
        return value or "not measured"
    names = {"grid": "`python -m jilc grid=kp_lp output.figures=false`",
             "utilisation": "the grid's lane-trials that were trials of a run",
             "calibration": "`python -m jilc.calibrate calibration.samples=340 calibration.refine_best=0 "
                            "calibration.fine_dt=0`",
             "sweep": "`python -m jilc -m +sweeps=gain_grid`, basic launcher over `hydra/launcher=batched`"}
    return table(["workload", "before", "after", "target"],
                 [[names[k], cell(before, k, None), cell(after, k, None), USER_TARGETS[k]] for k in names])


def _lane_row(bench: dict, impl: str = "jax", **where):
    rows = _bench_rows(bench.get("results", []), impl, dtype="float64", **where)
    return max(rows, key=lambda r: r["devices"]) if rows else None


def user_targets(out: dict) -> dict:
    """Issue 32's targets against the ``after`` rows of ``bench_user.json``: for each,
    the measured value, the target, the factor missed (target over measured, >= 1
    read as the way to go; below 1 met) and what bounds it, each number from the
    file: the grid's device work at the bench's rate of its stream's width
    (``lane.after``), the calibration's trial-steps per variant at the bench's
    variants rate, the lane bounds of one width, the sweep's time outside the engine,
    and the lane rate's kernels (``kernel_profile``)."""
    after = user_rows(out["after"]["user"])
    lane = (out.get("lane") or {}).get("after") or {}
    prof = out.get("kernel_profile")
    t = {}
    g = after.get("grid")
    if g:
        ln = g["lanes"]
        t["grid"] = dict(measured=g["wall_s"], target=35.0, factor=g["wall_s"] / 35.0, engine_s=g["engine_s"],
                         outside_engine_s=g["wall_s"] - g["engine_s"])
        if ln.get("calls_s"):
            calls = ln["lane_trials"] // ln["width"]
            rate = ln["lane_samples"] / ln["calls_s"]  # the calls' own rate (the first call's samples are few)
            t["grid"].update(width=ln["width"], calls=calls, first_call_s=ln["first_call_s"], calls_s=ln["calls_s"],
                             rate=rate, host_s=g["engine_s"] - ln["first_call_s"] - ln["calls_s"],
                             own_s=g["cut_from_trials"]["own_samples"] / rate,
                             slowest_s=(g["lane_bounds"]["max_trials"] * ln["width"] * g["cut_from_trials"]["samples"]
                                        / rate))
            bench = _lane_row(lane, batch=ln["width"])
            if bench:
                t["grid"]["bench_rate"] = bench["trial_steps_per_s"]
        u = g.get("lane_bounds")
        if u:
            t["utilisation"] = dict(measured=g["utilisation"], target=0.9, factor=0.9 / g["utilisation"], **u)
    c = after.get("calibration")
    if c:
        t["calibration"] = dict(measured=c["variants_per_s"], target=12.0, factor=12.0 / c["variants_per_s"],
                                trial_steps_per_variant=c.get("trial_steps_per_variant"),
                                trials_per_variant=c.get("trials_per_variant"))
        v = _lane_row(lane, "jax-variants")
        if v and c.get("trial_steps_per_variant"):
            t["calibration"].update(variants_rate=v["trial_steps_per_s"], variants_batch=v["batch"],
                                    ceiling=v["trial_steps_per_s"] / c["trial_steps_per_variant"])
    w = after.get("sweep")
    if w:
        t["sweep"] = dict(measured=w["gain"], target=3.0, factor=3.0 / w["gain"])
        b = w["batched"]
        if "engine_s" in b:
            t["sweep"].update(jobs=b["jobs"], batched_engine_s=b["engine_s"],
                              batched_outside_per_job_s=b["outside_engine_per_job_s"],
                              basic_outside_per_job_s=w["basic"]["outside_engine_per_job_s"],
                              ceiling=w["basic_s"] / (w["batched_s"] - b["engine_s"]))
    r = _lane_row(lane, batch=1024)
    if r:
        t["lane_rate"] = dict(measured=r["trial_steps_per_s"], target=3e7, factor=3e7 / r["trial_steps_per_s"],
                              devices=r["devices"])
        if prof:
            ks = [k for k in prof["kernels"] if k["calls"] >= prof["steps"]]  # a kernel (at least) every sample
            mca = [k for k in ks if k.get("mca_cycles") and k.get("lanes", 1) > 1]  # vector loops over the runs
            t["lane_rate"].update(needed_us=prof["batch"] * r["devices"] / 3e7 * 1e6,  # per sample, per core
                                  kernels=len(ks), us_per_step=prof["untraced_us_per_step"],
                                  one_core_rate=prof["trial_steps_per_s"],
                                  us_per_kernel=prof["kernels_us_per_step"] / max(1, len(ks)))
            if mca and prof.get("clock_ghz"):
                per_device = prof["padded"] // prof["devices"]
                floor_us = sum(k["mca_cycles"] * math.ceil(per_device / k["lanes"]) * k["calls"] / prof["steps"]
                               for k in mca) / (prof["clock_ghz"] * 1e3)
                covered = sum(k["us_per_step"] for k in mca)
                t["lane_rate"].update(mca_kernels=len(mca), mca_floor_us=floor_us, mca_measured_us=covered)
    return t


def _targets_table(t: dict) -> str:
    def miss(x):
        return "met" if x["factor"] <= 1 else f"missed by {x['factor']:.2f}×"
    rows = []
    if "grid" in t:
        g = t["grid"]
        bound = f"engine {g['engine_s']:.0f} s, start-up and writing {g['outside_engine_s']:.0f} s"
        if "calls_s" in g:
            bound += (f"; in the engine call the first call (compile and one trial) {g['first_call_s']:.0f} s, the "
                      f"other {g['calls'] - 1} calls of {g['width']} lanes {g['calls_s']:.0f} s "
                      f"({sci(g['rate'], 2)} lane-steps/s, empty lanes included")
            if "bench_rate" in g:
                bound += f"; the bench's row of {g['width']} runs: {sci(g['bench_rate'], 2)} trial-steps/s"
            bound += (f"), the host's work between calls {g['host_s']:.0f} s; at the calls' rate the runs' own "
                      f"samples alone take {g['own_s']:.0f} s, and the slowest run's "
                      f"{t['utilisation']['max_trials']} trials, one call each, {g['slowest_s']:.0f} s")
        rows.append(["`grid=kp_lp` end to end", f"{g['measured']:.0f} s", "≤ 35 s", miss(g), bound])
    if "utilisation" in t:
        u = t["utilisation"]
        bound = (f"one width of {u['lanes']} lanes over runs of {u['mean_trials']:.1f} trials on average and "
                 f"{u['max_trials']} at most: in queue order {u['queue_order']:.1%} (replayed from the trial "
                 f"counts), longest first {u['longest_first']:.1%}, no schedule of that width above "
                 f"{u['ceiling']:.1%}")
        rows.append(["the grid's busy lane-trials", f"{u['measured']:.1%}", "≥ 90 %", miss(u), bound])
    if "calibration" in t:
        c = t["calibration"]
        bound = "not measured"
        if "ceiling" in c:
            bound = (f"{c['trials_per_variant']:.0f} trials of {sci(c['trial_steps_per_variant'] / c['trials_per_variant'], 2)}"
                     f" samples per variant ({sci(c['trial_steps_per_variant'], 2)} trial-steps); at the bench's "
                     f"rate for {c['variants_batch']} variants ({sci(c['variants_rate'], 2)} trial-steps/s) at most "
                     f"{c['ceiling']:.1f} variants/s")
        rows.append(["calibration", f"{c['measured']:.1f} variants/s", "≥ 12 variants/s", miss(c), bound])
    if "sweep" in t:
        w = t["sweep"]
        bound = "not measured"
        if "ceiling" in w:
            bound = (f"{w['jobs']} jobs; outside the engine call {w['batched_outside_per_job_s']:.1f} s per job "
                     f"batched against {w['basic_outside_per_job_s']:.1f} s basic: even with no engine time the "
                     f"batched sweep would be {w['ceiling']:.2f}× the basic one")
        rows.append(["`+sweeps=gain_grid` batched over basic", f"{w['measured']:.2f}×", "≥ 3×", miss(w), bound])
    if "lane_rate" in t:
        r = t["lane_rate"]
        bound = "not measured"
        if "kernels" in r:
            bound = (f"the target asks {r['needed_us']:.0f} µs per sample of 1,024 runs on each of "
                     f"{r['devices']} cores; one core took {r['us_per_step']:.0f} µs ({sci(r['one_core_rate'], 2)} "
                     f"trial-steps/s) in {r['kernels']} kernels, {r['us_per_kernel']:.1f} µs each on average")
            if "mca_floor_us" in r:
                bound += (f"; llvm-mca's steady state of the {r['mca_kernels']} vector loops is "
                          f"{r['mca_floor_us']:.0f} µs of their measured {r['mca_measured_us']:.0f} µs")
        rows.append(["lane rate, batch 1,024, float64", f"{sci(r['measured'], 2)} trial-steps/s "
                     f"({r['devices']} devices)", "≥ 3e7", miss(r), bound])
    return table(["target", "measured", "goal", "", "what bounds it (measured)"], rows)


def user_source() -> dict:
    out = _read(RESULTS / "bench_user.json")
    before, after = user_rows(out["before"]["user"]), user_rows(out["after"]["user"])
    targets = user_targets(out)
    return dict(json=out, meta=out["meta"], before=before, after=after, table=user_table(before, after),
                targets=targets, targets_table=_targets_table(targets))


def robust_source() -> dict:
    """``docs/results/robust.json``: the summary.json of ``python -m jilc +experiment=robust``
    (docs/robust.md): its runs' floors and claims (``jilc.results.robust``)."""
    from jilc.results import robust

    summary = _read(RESULTS / "robust.json")
    rows = robust.robust_rows(summary)
    return {**summary, "tables": robust.tables(rows), "claims": robust.claims(rows),
            "tail": robust.TAIL, "factor": robust.FACTOR}


def laws_source() -> dict:
    """``docs/results/laws.json``: the record of ``python -m jilc +experiment=laws``
    (docs/laws.md#the-comparison, ``jilc.results.laws``): its table and the certificates'
    agreement with the runs."""
    from jilc.results import laws

    rec = _read(RESULTS / "laws.json")
    res = [r["cg_residual"] for r in rec["runs"] if r["cg_residual"] is not None]
    return {**rec, "table": laws.table(rec), "agreement": laws.agreement(rec), "count": len(rec["runs"]),
            "converged": sum(r["converged"] for r in rec["runs"]),
            "diverged": sum(r["diverged"] for r in rec["runs"]),
            "cg_residual_max": max(res) if res else float("nan")}


def tuning_limited_source() -> dict:
    """``docs/tuning_limited.json``: ``python -m jilc.tune grid=kp_lp`` under a binding
    torque limit and encoder noise (docs/robust.md#the-tuner)."""
    t = _read(ROOT / "docs" / "tuning_limited.json")
    return {**t, "tables": tuning_tables(t)}


def realarm_source() -> dict:
    """``docs/results/bench_realarm.json``: ``python -m jilc.bench --real-arm`` before and
    after the real arm's throughput changes (docs/robust.md#throughput)."""
    from jilc.bench import realarm

    return realarm.page(_read(RESULTS / "bench_realarm.json"))


SOURCES = {"user": user_source, "bench": bench_source, "tuning": tuning_source, "paper": paper_source,
           "calibration": calibration_source, "identification": identification_source, "jobs": jobs_source,
           "stepwise": stepwise_source, "mjx": mjx_source, "robust": robust_source, "laws": laws_source,
           "realarm": realarm_source, "tuning_limited": tuning_limited_source}


@lru_cache(maxsize=None)
def source(name: str) -> dict:
    """One source, loaded once per process."""
    return SOURCES[name]()


def lookup(name: str):
    """The value at a dotted ``name`` (``source.key.0.key``); KeyError naming it if absent."""
    head, *path = name.split(".")
    if head not in SOURCES:
        raise KeyError(f"{name}: no source {head!r}; the sources are {sorted(SOURCES)}")
    value = source(head)
    for i, part in enumerate(path):
        try:
            value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise KeyError(f"{name}: {'.'.join([head, *path[:i + 1]])} is not in its file") from None
    return value


def render(markdown: str) -> str:
    """``markdown`` with every placeholder replaced by its value."""
    return PLACEHOLDER.sub(lambda m: fmt(lookup(m.group(1)), m.group(2)), markdown)


def placeholders(markdown: str) -> list:
    """The names of the placeholders in ``markdown``, in order."""
    return [m.group(1) for m in PLACEHOLDER.finditer(markdown)]


def on_page_markdown(markdown, page, config, files):
    try:
        return render(markdown)
    except KeyError as err:
        from mkdocs.exceptions import PluginError

        raise PluginError(f"{page.file.src_uri}: {err.args[0]}") from None


SPHINX_ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|obj|exc):(<code>)~?")


def on_page_content(html, page, config, files):
    """The docstrings' Sphinx roles (``:class:`Gains```) as plain code on the API page."""
    return SPHINX_ROLE.sub(r"\1", html)


def _on_files(files, config):
    from mkdocs.structure.files import File

    for uri in NOTEBOOKS:  # a file of the checkout, served at its path in the checkout
        files.append(File(uri, src_dir=str(ROOT), dest_dir=config.site_dir,
                          use_directory_urls=config.use_directory_urls))
    return files


try:  # before mkdocs-jupyter's on_files, which turns .ipynb files into pages
    from mkdocs.plugins import event_priority

    on_files = event_priority(100)(_on_files)
except ImportError:  # imported without mkdocs (the tests read the renderers only)
    on_files = _on_files
