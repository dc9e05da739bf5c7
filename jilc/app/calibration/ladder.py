"""The parsimony ladder into a directory (``python -m jilc.calibrate ladder.enabled=true``).

Files (each written atomically):

* ``calibration_ladder.json``: the provenance (seed, settings, each family's space,
  the code's commit), the wall time and variants per second, and per family its
  screen's goal statistics, its re-ranked variants with their counts at both steps,
  and its best with the held-out checks; the chosen default and why;
* ``calibration_screen.json``: every screened variant's unknowns, counts, claims and
  distance, per family (what the figures read);
* ``calibration_counts.png``, ``calibration_pairs.png``, ``calibration_ladder.png``.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ...calibrate.families import family
from ...calibrate.ladder import (Climb, choose_default, log_error_ratio, meets_goal, rerank, screen_family,
                                screen_from_record, with_fine_off, with_fine_off_all)
from ...calibrate.score import Scores, CLAIM_NAMES, PAPER_ITERATIONS, PAPER_RUNS, PAPER_SET1_FINAL, SCORED, within_goal
from ...calibrate.space import Space
from ...engine.batch import PLACEMENTS
from ...results.atomic import atomic_write_text, staged_files
from ..paths import without_own_searchpath
from .job import FACTORS, space_and_settings

__all__ = ["run_ladder", "UNKNOWN_COLUMNS", "variant_row"]

# The columns of a variant in the result files: the unknowns as the model uses them
# (the estimate's final factors, after the scaling to rho).
UNKNOWN_COLUMNS = ("radius", "mass_1", "mass_2", "mass_3", "com_1", "com_2", "com_3", "inertia_1", "inertia_2",
                   "inertia_3", "co_margin", "scale")


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=30,
                              cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def provenance() -> dict:
    """The code's commit and whether the work tree differed from it."""
    return dict(commit=_git("rev-parse", "HEAD"), dirty=bool(_git("status", "--porcelain", "--", "jilc")))


def _space_dict(space: Space) -> dict:
    out = {}
    for k, v in vars(space).items():
        out[k] = dict(low=v.low, high=v.high, log=v.log) if hasattr(v, "low") else (list(v) if isinstance(v, tuple) else v)
    return out


def _unknowns(c: Climb, idx) -> dict:
    """Columns of UNKNOWN_COLUMNS (+ placement) for the screen's variants ``idx``."""
    v, f = c.screen.variants.take(idx), c.screen.factors[idx]
    cols = dict(radius=v.radius)
    for r, name in enumerate(("mass", "com", "inertia")):
        for j in range(f.shape[2]):
            cols[f"{name}_{j + 1}"] = f[:, r, j]
    cols.update(co_margin=v.co_margin, scale=v.scale)
    cols["placement"] = np.asarray([PLACEMENTS[i] for i in v.placement])
    return cols


def _round(x, digits: int = 6):
    if isinstance(x, (float, np.floating)):
        return float(f"{float(x):.{digits}g}")
    return x


def variant_row(c: Climb, i: int) -> dict:
    """The unknowns of screen variant ``i`` as plain values."""
    return {k: (str(v[0]) if k == "placement" else _round(v[0])) for k, v in _unknowns(c, [i]).items()}


def overrides(row: dict) -> list:
    """The main job's config overrides that run a variant row (``python -m jilc ...``)."""
    lst = lambda name: "[" + ",".join(f"{row[f'{name}_{j}']:.6g}" for j in (1, 2, 3)) + "]"
    return [f"robot.radius={row['radius']:.6g}", f"estimate.radius={row['radius']:.6g}",
            f"estimate.mass_scale={lst('mass')}", f"estimate.com_scale={lst('com')}",
            f"estimate.inertia_scale={lst('inertia')}", f"ilc.co_margin={row['co_margin']:.6g}",
            f"disturbance.placement={row['placement']}", f"disturbance.scale={row['scale']:.6g}"]


def _counts(s, k: int, off=None) -> dict:
    out = dict(iterations=s.iterations[k].tolist(), cut_trials=s.cut_trials[k].tolist(),
               bea_main_joint=(s.main_joint[k] + 1).tolist(), distance=int(s.distance[k]),
               score=float(s.score[k]), claims=dict(zip(CLAIM_NAMES, s.claims[k].tolist())))
    if off is not None:
        out["iterations_disturbance_off"] = off.iterations[0].tolist()
        out["cut_trials_disturbance_off"] = off.cut_trials[0].tolist()
    else:
        out["claims"][CLAIM_NAMES[-1]] = None  # not evaluated
    return out


def family_record(c: Climb, offs) -> dict:
    """One family's entry of ``calibration_ladder.json``."""
    fam, s = c.family, c.screen.scores
    goal = within_goal(s) & c.screen.reached
    cols = _unknowns(c, np.flatnonzero(goal))
    ranges = {k: ([_round(v.min()), _round(v.max())] if k != "placement" else sorted(set(v.tolist())))
              for k, v in cols.items()} if goal.any() else {}
    best = int(c.fine_index[0])
    row = variant_row(c, best)
    reranked = []
    for r, i in enumerate(c.fine_index):
        reranked.append(dict(fine_rank=r, screen_rank=int(np.flatnonzero(c.order == i)[0]), **variant_row(c, int(i)),
                             coarse=_counts(s, int(i)), fine=_counts(c.fine, r)))
    ratio = log_error_ratio(c.final_error)
    return dict(
        name=fam.name, free=fam.free, relaxation=fam.relaxation, space=_space_dict(fam.space),
        screened=int(len(c.screen.rho)), reached_rho=int(c.screen.reached.sum()), seconds=c.seconds,
        screen_best_distance=int(s.distance[c.order[0]]),
        goal_at_dt=dict(count=int(goal.sum()), claims=f"1-{SCORED}", ranges=ranges),
        reranked=reranked,
        best=dict(**row, overrides=overrides(row), coarse=_counts(c.coarse_off, 0, offs[0]),
                  fine=_counts(c.fine_off, 0, offs[1]), meets_goal_fine=bool(meets_goal(c.fine_off)[0]),
                  meets_goal_coarse=bool(meets_goal(c.coarse_off)[0]),
                  set1_final_error=np.asarray(c.final_error).tolist(),
                  set1_final_log10_ratio=[[_round(x, 3) for x in r] for r in ratio.tolist()]),
    )


def screen_record(c: Climb) -> dict:
    """Every screened variant of one family (best first at dt), for the figures."""
    o = c.order
    cols = {k: ([str(x) for x in v] if k == "placement" else [_round(x) for x in v.tolist()])
            for k, v in _unknowns(c, o).items()}
    s = c.screen.scores
    return dict(**cols, reached=c.screen.reached[o].tolist(), iterations=s.iterations[o].tolist(),
                claims=s.claims[o, :SCORED].tolist(), distance=s.distance[o].tolist())


def _progress(name: str, stream=sys.stderr):
    def show(stage, done, total):
        stream.write(f"\r{name}: stage {stage}: {done}/{total} variants   ")
        if done == total:
            stream.write("\n")
        stream.flush()
    return show


PARTIAL = "calibration_rerank_partial.npz"  # the finished fine calls of a re-rank (resume=true reads it)


def _fine_progress(outdir: Path, stream=sys.stderr):
    def show(done, total, seconds, parts):
        stream.write(f"re-rank at fine_dt: {done}/{total} variants, {seconds:.0f} s, "
                     f"{done / max(seconds, 1e-9):.4f} variants per s\n")
        stream.flush()
        flat = {f"{k}_{name}": np.asarray(x) for k, (sc, err) in enumerate(parts)
                for name, x in [*zip(Scores._fields, sc), ("final", err)]}
        tmp = outdir / (PARTIAL + ".tmp.npz")
        np.savez(tmp, calls=len(parts), seconds=seconds, **flat)
        tmp.replace(outdir / PARTIAL)
    return show


def _partial(outdir: Path, given_seconds) -> tuple:
    """(the finished fine calls of an interrupted re-rank in ``outdir``, the seconds they
    took): (None, 0) where there are none. The seconds are the file's, else
    ``ladder.done_seconds`` (a partial file written without them)."""
    p = outdir / PARTIAL
    if not p.is_file():
        return None, 0.0
    z = np.load(p)
    parts = [(Scores(*[z[f"{k}_{name}"] for name in Scores._fields]), z[f"{k}_final"]) for k in range(int(z["calls"]))]
    if "seconds" in z.files:
        return parts, float(z["seconds"])
    if given_seconds is None:
        raise ValueError(f"ladder.done_seconds: {p} records no time; give the fine seconds of its calls")
    return parts, float(given_seconds)


def _recorded_screens(lad: dict, fams, settings) -> tuple:
    """(screens, screen seconds per family, the recording ladder's summary) of ``ladder.screen``."""
    rows = json.loads(Path(lad["screen"]).read_text())
    prior = json.loads(Path(lad["screen_summary"]).read_text()) if lad.get("screen_summary") else None
    missing = [f.name for f in fams if f.name not in rows]
    if missing:
        raise ValueError(f"ladder.screen: {lad['screen']} has no family {missing[0]!r}")
    seconds = {f["name"]: f["seconds"]["screen"] for f in prior["families"]} if prior else {}
    return ([screen_from_record(rows[f.name], settings.max_iterations, settings.penalty) for f in fams],
            [seconds.get(f.name, float("nan")) for f in fams], prior)


def pairs_family(screens: dict) -> str:
    """The family of the pairs figure: most screened variants that meet the goal at the
    screen's step but for claim 5 (ties: the later, freer family)."""
    from ...plots.calibration import goal_mask

    return max(reversed(list(screens)), key=lambda f: int(goal_mask(screens[f], skip=(4,)).sum()))


def run_ladder(cfg: dict, outdir) -> dict:
    """Climb the ladder of ``cfg["ladder"]["families"]`` with the ``calibration`` settings:
    screen each family (or read ``ladder.screen``), re-rank the best of all families
    at ``fine_dt`` pooled in one sequence of engine calls, check the held-out measures,
    choose the default."""
    from ...plots.calibration import plot_counts, plot_ladder, plot_pairs

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    _, settings = space_and_settings(cfg["calibration"])
    lad = cfg["ladder"]
    fams = [family(n) for n in lad["families"]]
    origin = provenance()  # the code that runs, before any file may change
    t0 = time.perf_counter()
    prior = None
    if lad.get("screen"):
        screens, screen_s, prior = _recorded_screens(lad, fams, settings)
    else:
        screens, screen_s = [], []
        for fam in fams:
            fam_settings = dataclasses.replace(
                settings, samples=min(settings.samples, lad["samples_per_free"] * max(fam.free, 1)))
            t = time.perf_counter()
            screens.append(screen_family(fam, fam_settings, progress=_progress(fam.name) if cfg.get("progress", True)
                                         else None))
            screen_s.append(time.perf_counter() - t)
    counts = [min(int(lad["rerank_discrete"]), len(e.reached)) if f.discrete else int(lad["rerank"])
              for f, e in zip(fams, screens)]
    t1 = time.perf_counter()
    done, done_seconds = _partial(outdir, lad.get("done_seconds")) if cfg.get("resume") else (None, 0.0)
    ranked = rerank(fams, screens, settings, counts, on_batch=_fine_progress(outdir), done=done,
                    done_seconds=done_seconds)
    climbs = [c._replace(seconds=dict(c.seconds, screen=s)) for (c, _), s in zip(ranked, screen_s)]
    offs_of = [(off, None) for _, off in ranked]
    if lad.get("claim7_at_fine", "decisive") == "all":  # claim 7 at fine_dt for every family's best
        climbs, offs = with_fine_off_all(climbs, settings)
        offs_of = [(a, b) for (a, _), b in zip(offs_of, offs)]
    for k, c in enumerate(climbs):  # claim 7 at fine_dt where it can decide the goal
        if offs_of[k][1] is None and meets_goal(c.fine_off._replace(claims=c.fine_off.claims | (np.arange(7) == 6)))[0]:
            climbs[k], off = with_fine_off(c, settings)
            offs_of[k] = (offs_of[k][0], off)
    k, reason = choose_default(climbs)
    if offs_of[k][1] is None:  # claim 7 of the default at fine_dt
        climbs[k], off = with_fine_off(climbs[k], settings)
        offs_of[k] = (offs_of[k][0], off)
    wall = time.perf_counter() - t0
    records, screen_recs = [], {}
    for c, offs in zip(climbs, offs_of):
        records.append(family_record(c, offs))
        screen_recs[c.family.name] = screen_record(c)
        b = records[-1]["best"]
        print(f"{c.family.name:<20} free {c.family.free:>2}  screened {records[-1]['screened']:>4}  "
              f"best@dt {b['coarse']['iterations']} d={b['coarse']['distance']}  "
              f"best@fine {b['fine']['iterations']} d={b['fine']['distance']} "
              f"claims {''.join('x' if v else '.' for v in b['fine']['claims'].values())}", flush=True)
    screened = sum(r["screened"] for r in records)
    reranked = sum(len(r["reranked"]) for r in records)
    rerank_s = sum(r["seconds"]["rerank"] for r in records)
    screen_total = sum(r["seconds"]["screen"] for r in records)
    command = " ".join(["python -m jilc.calibrate", *without_own_searchpath(sys.argv[1:])])
    prov = dict(**origin, seed=settings.seed, command=command)
    if prior is not None and "screen" in prior["provenance"]:  # that run read it too: the screen's own record
        prov["screen"] = prior["provenance"]["screen"]
    elif prior is not None:  # the screen was recorded by an earlier run of the ladder
        prov["screen"] = dict(prior["provenance"], wall_seconds=prior["wall_seconds"],
                              settings=prior["settings"], file=lad["screen"])
    summary = dict(
        provenance=prov,
        settings=dict(cfg["calibration"], space=None), ladder={k: v for k, v in lad.items()},
        paper=dict(runs=[f"{a}_{g}" for g, a in PAPER_RUNS], iterations=PAPER_ITERATIONS.tolist(),
                   set1_final_error=PAPER_SET1_FINAL.tolist(), claims=list(CLAIM_NAMES)),
        wall_seconds=wall, rerank_wall_seconds=time.perf_counter() - t1 + done_seconds if prior is not None else None,
        screened=screened, screen_seconds=screen_total, screen_variants_per_s=screened / screen_total,
        reranked=reranked, rerank_seconds=rerank_s, fine_variants_per_s=reranked / rerank_s,
        resumed=dict(fine_calls=len(done), fine_seconds=done_seconds) if done else None,
        families=records, default=dict(family=records[k]["name"], reason=reason),
    )
    atomic_write_text(outdir / "calibration_ladder.json", json.dumps(summary, indent=1, default=str))
    atomic_write_text(outdir / "calibration_screen.json", json.dumps(screen_recs, separators=(",", ":")))
    if cfg.get("figures", True):
        with staged_files(outdir) as stage:
            plain = [f.name for f in fams if not f.relaxation] or [fams[-1].name]
            plot_counts(screen_recs, stage / "calibration_counts.png", family=lad.get("figure_family") or plain[-1])
            plot_pairs(screen_recs, stage / "calibration_pairs.png", family=lad.get("figure_family") or pairs_family(screen_recs))
            plot_ladder(summary, stage / "calibration_ladder.png")
    print(f"default: {reason}")
    print(f"{screened} variants screened, {reranked} re-ranked at fine_dt ({summary['fine_variants_per_s']:.4f} "
          f"variants per s); ladder {wall:.0f} s; results in {outdir}")
    return summary


# ----------------------------------------------------------------------------- docs tables

CLAIM_TEXT = ("CO needs fewer iterations than BEA for every set",
              "every run reaches mu with the disturbance on",
              "set 2: fewer BEA cut trials than set 1, no more CO cut trials",
              "set 2 needs more iterations than set 1, for both",
              "joint 3 cuts most BEA trials for sets 1 and 2, joint 2 for set 3",
              "set 3 needs the fewest iterations, for both",
              "the disturbance off: every count within max(2, 20 %) of the count with it")


def _its(x) -> str:
    return " ".join(str(v) for v in x)


def _held(claims: dict) -> str:
    failed = [str(k + 1) for k, v in enumerate(claims.values()) if v is False]
    unknown = [str(k + 1) for k, v in enumerate(claims.values()) if v is None]
    out = f"{sum(v is True for v in claims.values())}/7"
    out += f" (fail: {', '.join(failed)})" if failed else ""
    out += " (7 not run)" if unknown else ""
    return out


def markdown_tables(summary: dict) -> dict:
    """The docs' tables of a ladder (docs/calibration.md prints them verbatim; a test
    regenerates them from docs/results/calibration.json): ``run``, ``ladder``,
    ``default``, ``claims`` and ``errors``."""
    fams = summary["families"]
    rows = ["| family | free | screened | meet the goal at 1e-3 | best at 1e-3 (distance) | "
            "best at 1e-5 (distance) | claims at 1e-5 | placement |", "|---|---|---|---|---|---|---|---|"]
    for f in fams:
        b = f["best"]
        name = f["name"] + (" (relaxation)" if f["relaxation"] else "")
        rows.append(f"| {name} | {f['free']} | {f['screened']} | {f['goal_at_dt']['count']} | "
                    f"{_its(b['coarse']['iterations'])} ({b['coarse']['distance']}) | "
                    f"{_its(b['fine']['iterations'])} ({b['fine']['distance']}) | {_held(b['fine']['claims'])} | "
                    f"{b['placement']} |")
    d = next(f for f in fams if f["name"] == summary["default"]["family"])
    b = d["best"]
    runs = ("BEA set 1", "CO set 1", "BEA set 2", "CO set 2", "BEA set 3", "CO set 3")
    default = ["| run | paper | dt = 1e-5 (cut trials) | dt = 1e-3 (cut trials) | 1e-5, disturbance off | "
               "1e-3, disturbance off |", "|---|---|---|---|---|---|"]
    off_f = b["fine"].get("iterations_disturbance_off", ["–"] * 6)
    for k, r in enumerate(runs):
        default.append(f"| {r} | {summary['paper']['iterations'][k]} | **{b['fine']['iterations'][k]}** "
                       f"({b['fine']['cut_trials'][k]}) | {b['coarse']['iterations'][k]} ({b['coarse']['cut_trials'][k]}) | "
                       f"{off_f[k]} | {b['coarse']['iterations_disturbance_off'][k]} |")
    default.append(f"| sum \\|jilc − paper\\| | | **{b['fine']['distance']}** | {b['coarse']['distance']} | | |")
    claims = ["| claim | scored | dt = 1e-5 | dt = 1e-3 |", "|---|---|---|---|"]
    word = {True: "holds", False: "fails", None: "not run"}
    for k, name in enumerate(CLAIM_NAMES):
        claims.append(f"| {k + 1}. {CLAIM_TEXT[k]} (`{name}`) | {'yes' if k < SCORED else 'held out'} | "
                      f"{word[b['fine']['claims'][name]]} | {word[b['coarse']['claims'][name]]} |")
    ratio = b["set1_final_log10_ratio"]
    errors = ["| set 1 | joint 1 | joint 2 | joint 3 |", "|---|---|---|---|"]
    for a, algo in enumerate(("BEA", "CO")):
        errors.append(f"| {algo}: jilc (paper) | " + " | ".join(
            f"{b['set1_final_error'][a][j]:.2e} ({summary['paper']['set1_final_error'][a][j]:.2e})" for j in range(3)) + " |")
        errors.append(f"| {algo}: log10 ratio | " + " | ".join(f"{ratio[a][j]:+.2f}" for j in range(3)) + " |")
    prov = summary["provenance"]
    screen = prov.get("screen", prov)  # the run that screened (an earlier one where the screen was read)
    screen_wall = summary.get("screen_seconds") or summary["wall_seconds"]  # the screens' own seconds
    rerank_wall = summary.get("rerank_wall_seconds") or summary["wall_seconds"]
    per_call = summary["settings"].get("fine_batch_variants") or sum(len(f["reranked"]) for f in fams)
    run = ["| stage | variants | variants per engine call | wall time | variants per s | commit |",
           "|---|---|---|---|---|---|",
           f"| screen at dt = 1e-3 | {summary['screened']:,} | {screen.get('settings', summary['settings'])['batch_variants']} | "
           f"{screen_wall:,.0f} s | {summary['screen_variants_per_s']:.2f} | `{screen['commit'][:10]}` |",
           f"| re-rank at dt = 1e-5 (and 1e-3) | {sum(len(f['reranked']) for f in fams)} | {per_call} | "
           f"{rerank_wall:,.0f} s | {summary['fine_variants_per_s']:.4f} | `{prov['commit'][:10]}` |"]
    return dict(run="\n".join(run), ladder="\n".join(rows), default="\n".join(default),
                claims="\n".join(claims), errors="\n".join(errors))


def ranges_table(screens: dict, skip=(4,)) -> str:
    """Per family: how many screened variants have every count within +-2 of the paper's
    and claims 1-6 held (the goal at the screen's step), how many do but for the claims
    in ``skip`` (0-based; default claim 5), and the range of each unknown among the latter."""
    from ...plots.calibration import free_columns, goal_mask

    head = ["| family | goal at 1e-3 | all but claim 5 | unknowns among those (min–max) |", "|---|---|---|---|"]
    for name, s in screens.items():
        near = goal_mask(s, skip=skip)
        cells = []
        for k in free_columns(s):
            x = np.asarray(s[k], float)[near]
            if x.size:
                cells.append(f"{k} {x.min():.3g}–{x.max():.3g}")
        if near.any():
            cells.append("placement " + ", ".join(sorted(set(np.asarray(s["placement"])[near].tolist()))))
        head.append(f"| {name} | {int(goal_mask(s).sum())} | {int(near.sum())} | {'; '.join(cells) or '–'} |")
    return "\n".join(head)
