"""One calibration into a directory: the search, its files, its figures, resume.

Files (each written atomically; ``calibration.json`` last, marking a finished run):

* ``calibration.csv``: one row per variant, best first (its unknowns, rho, the six
  iteration and cut counts, the claims, distance and score);
* ``calibration.npz``: the same as arrays (what the figures read);
* ``calibration.json``: the settings, the best variants, the command that runs the
  best one as the main job, and its re-run at ``fine_dt``;
* ``score_distribution.png``, ``sensitivity.png``;
* ``calibration_state.npz`` while it runs: the variants evaluated so far, so that an
  interrupted calibration resumes where it stopped (``resume=true``).
"""

from __future__ import annotations

import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ...engine.batch import PLACEMENTS
from ...engine.memory import check_memory
from ...model.robot import paper_robot, stack_robots
from ...model.variants import rho_on_grid, with_link_errors
from ...results.atomic import atomic_write_bytes, atomic_write_text, staged_files
from ...results.rows import write_csv
from ...calibrate.run import RUNS_PER_VARIANT, Evaluation, Settings, calibrate, evaluate, rank
from ...calibrate.score import CLAIM_NAMES as SCORE_CLAIMS
from ...calibrate.score import PAPER_ITERATIONS, PAPER_RUNS, SCORED, Scores
from ...calibrate.space import Range, Space, Variants, draw

__all__ = ["space_and_settings", "run_calibration", "variant_overrides", "STATE"]

STATE = "calibration_state.npz"
CLAIM_NAMES = SCORE_CLAIMS[:SCORED]  # the claims a search scores (claim 7 needs runs it does not make)


def space_and_settings(cfg: dict) -> tuple:
    """(Space, Settings) of a plain ``calibration`` config dict; checked (keys in errors)."""
    c = dict(cfg)
    sp = dict(c.pop("space"))
    ranges = {k: Range(float(v["low"]), float(v["high"]), bool(v.get("log", False)))
              for k, v in sp.items() if isinstance(v, dict)}
    space = Space(**ranges, placements=tuple(sp["placements"]), target_rho=sp["target_rho"])
    settings = Settings(**{k: v for k, v in c.items() if k in Settings.__dataclass_fields__})
    space.check()
    settings.check()
    return space, settings


def _check_before_work(space: Space, settings: Settings) -> None:
    """Memory of one engine call and reachability of the target rho, before any run."""
    N = int(round(2 * math.pi / settings.dt))
    try:
        check_memory(settings.batch_variants * RUNS_PER_VARIANT, N, 3, settings.max_iterations)
    except ValueError as err:
        raise ValueError(f"calibration.batch_variants: {err}") from None
    if space.target_rho is not None:  # the largest errors the search may scale to
        v = draw(space, min(settings.samples, 512), np.random.default_rng(settings.seed))
        robot = stack_robots([paper_robot(float(r)) for r in v.radius])
        worst = with_link_errors(robot, v.mass_error ** 8, v.com_error ** 8, v.inertia_error ** 8)
        if not np.any(rho_on_grid(robot, worst) >= space.target_rho):
            raise ValueError(f"calibration.space.target_rho: no variant in the ranges reaches rho = "
                             f"{space.target_rho} (widen the error ranges)")


def _state_bytes(e: Evaluation, fingerprint: str) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, fingerprint=np.asarray(fingerprint), rho=e.rho, reached=e.reached, stage=e.stage,
             factors=e.factors,
             **{f"v_{k}": v for k, v in e.variants._asdict().items()},
             **{f"s_{k}": v for k, v in e.scores._asdict().items()})
    return buf.getvalue()


def _load_state(path: Path, fingerprint: str) -> Evaluation:
    with np.load(path, allow_pickle=False) as z:
        if str(z["fingerprint"]) != fingerprint:
            raise ValueError(f"resume: {path} was written by a different calibration config; remove it")
        return Evaluation(Variants(**{k: z[f"v_{k}"] for k in Variants._fields}), z["rho"], z["reached"],
                          Scores(**{k: z[f"s_{k}"] for k in Scores._fields}), z["stage"], z["factors"])


FACTORS = ("mass_scale", "com_scale", "inertia_scale")  # the rows of Evaluation.factors


def variant_overrides(e: Evaluation, i: int) -> list:
    """The main job's config overrides that run variant ``i`` (``python -m jilc ...``)."""
    v, f = e.variants.take([i]), dict(zip(FACTORS, e.factors[i]))
    lst = lambda a: "[" + ",".join(f"{x:.6g}" for x in a) + "]"
    return [f"robot.radius={v.radius[0]:.6g}", f"estimate.radius={v.radius[0]:.6g}",
            f"estimate.mass_scale={lst(f['mass_scale'])}", f"estimate.com_scale={lst(f['com_scale'])}",
            f"estimate.inertia_scale={lst(f['inertia_scale'])}",
            f"ilc.co_margin={v.co_margin[0]:.6g}", f"disturbance.placement={PLACEMENTS[v.placement[0]]}",
            f"disturbance.scale={v.scale[0]:.6g}"]


def _columns(space: Space, e: Evaluation, order) -> dict:
    """Flat columns of every variant (best first), for the CSV and the npz."""
    v, s = e.variants.take(order), e.scores
    f = dict(zip(FACTORS, np.moveaxis(e.factors[order], 1, 0)))
    cols = {"rank": np.arange(len(order)), "stage": e.stage[order], "radius": v.radius,
            "placement": np.asarray([PLACEMENTS[i] for i in v.placement]), "scale": v.scale,
            "co_margin": v.co_margin, "rho": e.rho[order], "reached_rho": e.reached[order]}
    for name in ("mass_scale", "com_scale", "inertia_scale"):
        for j in range(f[name].shape[1]):
            cols[f"{name.split('_')[0]}_error_{j + 1}"] = f[name][:, j]
    for r, (g, a) in enumerate(PAPER_RUNS):
        cols[f"iterations_{a}_{g}"] = s.iterations[order, r]
    for r, (g, a) in enumerate(PAPER_RUNS):
        cols[f"cuts_{a}_{g}"] = s.cut_trials[order, r]
    for k in range(3):
        cols[f"bea_main_joint_set{k + 1}"] = s.main_joint[order, k] + 1  # 1-based like the paper; 0 = none
    for k, name in enumerate(CLAIM_NAMES):
        cols[f"claim{k + 1}_{name}"] = s.claims[order, k]
    cols["claims_held"] = s.claims[order, :SCORED].sum(axis=-1)
    cols["distance"], cols["score"] = s.distance[order], s.score[order]
    return cols


def _fine_rerun(space: Space, settings: Settings, e: Evaluation, best: int) -> dict | None:
    """The best variant's six runs at ``fine_dt`` (the paper's 1e-5 by default)."""
    if not settings.fine_dt:
        return None
    t0 = time.perf_counter()
    _, _, s, _, _ = evaluate(space, settings, e.variants.take([best]), dt=settings.fine_dt)
    return dict(dt=settings.fine_dt, iterations=s.iterations[0].tolist(), cut_trials=s.cut_trials[0].tolist(),
                claims=s.claims[0, :SCORED].tolist(), distance=int(s.distance[0]),
                bea_main_joint=(s.main_joint[0] + 1).tolist(), seconds=time.perf_counter() - t0)


def _progress_bar(stream=sys.stderr, width: int = 24):
    def show(stage, done, total):
        bar = "#" * int(width * done / total) + "-" * (width - int(width * done / total))
        stream.write(f"\r[{bar}] stage {stage}: {done}/{total} variants   ")
        if done == total:
            stream.write("\n")
        stream.flush()
    return show


def run_calibration(cfg: dict, outdir, fingerprint: str = "") -> dict:
    """Run the calibration of ``cfg`` (its ``calibration`` node, plain) into ``outdir``."""
    from ...plots.calibration import plot_score_distribution, plot_sensitivity

    outdir = Path(outdir)
    space, settings = space_and_settings(cfg["calibration"])
    if cfg.get("resume") and (outdir / "calibration.json").is_file():
        print(f"complete, skipped: {outdir}")
        return json.loads((outdir / "calibration.json").read_text())
    _check_before_work(space, settings)
    state = outdir / STATE
    done = _load_state(state, fingerprint) if cfg.get("resume") and state.is_file() else None
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    e = calibrate(space, settings, done=done,
                  progress=_progress_bar() if cfg.get("progress", True) else None,
                  on_batch=lambda ev: atomic_write_bytes(state, _state_bytes(ev, fingerprint)))
    search_s = time.perf_counter() - t0
    order = rank(e)
    best = int(order[0])
    cols = _columns(space, e, order)
    fine = _fine_rerun(space, settings, e, best)
    rows = [{k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in cols.items()} for i in range(len(order))]
    write_csv(outdir / "calibration.csv", rows)
    buf = io.BytesIO()
    np.savez_compressed(buf, iterations=e.scores.iterations[order], paper_iterations=PAPER_ITERATIONS,
                        claims=e.scores.claims[order, :SCORED], **{k: v for k, v in cols.items() if k not in ("placement",)},
                        placement=cols["placement"].astype(str))
    atomic_write_bytes(outdir / "calibration.npz", buf.getvalue())
    arrays = dict(np.load(io.BytesIO(buf.getvalue())))
    if cfg.get("figures", True):
        with staged_files(outdir) as stage:
            plot_score_distribution(arrays, stage / "score_distribution.png")
            plot_sensitivity(arrays, stage / "sensitivity.png")
    top = rows[: int(cfg.get("top", 10))]
    summary = dict(variants=len(order), seconds=search_s, variants_per_s=len(order) / search_s,
                   best=rows[0], best_overrides=variant_overrides(e, best),
                   fine=fine, top=top, config=cfg)
    atomic_write_text(outdir / "calibration.json", json.dumps(summary, indent=1, default=str))
    state.unlink(missing_ok=True)
    print(format_best(top))
    print(f"best: python -m jilc {' '.join(summary['best_overrides'])}")
    if fine:
        print(f"best at dt={fine['dt']:g}: iterations {fine['iterations']}, claims {fine['claims']}")
    print(f"{len(order)} variants in {search_s:.0f} s ({len(order) / search_s:.2f} per s); results in {outdir}")
    return summary


def format_best(rows: list) -> str:
    """The best variants: unknowns, iterations (paper), claims held, distance."""
    head = (f"{'rank':>4} {'placement':<12} {'scale':>7} {'radius':>7} {'rho':>7}  iterations "
            f"(paper {' '.join(str(x) for x in PAPER_ITERATIONS)})   claims  dist")
    lines = [head, "-" * len(head)]
    for r in rows:
        its = " ".join(f"{r[f'iterations_{a}_{g}']:>2}" for g, a in PAPER_RUNS)
        claims = "".join("x" if r[f"claim{k + 1}_{n}"] else "." for k, n in enumerate(CLAIM_NAMES))
        lines.append(f"{r['rank']:>4} {r['placement']:<12} {r['scale']:>7.3g} {r['radius']:>7.3g} {r['rho']:>7.4f}  "
                     f"{its:<37} {claims:>6} {r['distance']:>5}")
    return "\n".join(lines)
