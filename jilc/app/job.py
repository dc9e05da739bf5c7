"""The Hydra entry point: config -> Experiment (plain arrays, validated) -> run -> files.

Only this module (and the sweep aggregation) sees Hydra. ``build_experiment`` takes
a plain dict, so a notebook can use it without Hydra too.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import engine as _ilc
from ..engine.memory import check_memory
from ..results import PAPER_ITERATIONS, atomic_write_bytes, atomic_write_text, find_runs, load, save_run
from ..model.reference import desired as paper_desired
from ..model.robot import Robot, paper_estimate, paper_robot

log = logging.getLogger("jilc")

ROOT = Path(__file__).resolve().parents[2]  # the checkout: conf/ and sweeps/ live here
CONFIG_DIR = ROOT / "conf"
GAIN_FIELDS = ("Kp", "Kv", "Lp", "Lv")


class ConfigError(ValueError):
    """A bad config value; the message names the key and the value."""


@dataclass(frozen=True)
class Experiment:
    """Everything one job runs, as plain arrays (the numerics never see the config)."""

    robot: Robot
    estimate: Robot
    gains: _ilc.Gains  # (B, n, n) each
    algorithms: tuple  # (B,) str
    gain_sets: tuple  # (B,) label of each run's gains
    kwargs: dict  # the remaining run_ilc keyword arguments
    grid: dict | None  # grid axes when the job is an in-process grid


def _key(cfg: dict, dotted: str):
    node = cfg
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"{dotted}: missing from the config")
        node = node[part]
    return node


def _number(cfg, key, *, low=None, high=None, low_open=False, integer=False):
    value = _key(cfg, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{key}: must be finite, got {value!r}")
    if integer and int(value) != value:
        raise ConfigError(f"{key}: expected an integer, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(f"{key}: must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(f"{key}: must be <= {high}, got {value!r}")
    return int(value) if integer else float(value)


def _vector(cfg, key, n, *, nonnegative=False):
    value = _key(cfg, key)
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected a list of {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise ConfigError(f"{key}: expected a list of {n} numbers, got {value!r}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{key}: must be finite, got {value!r}")
    if nonnegative and np.any(a < 0):
        raise ConfigError(f"{key}: must be >= 0, got {value!r}")
    return a


def _gain(value, n, key):
    a = np.asarray(value, dtype=np.float64) if value is not None else None
    if a is None or a.shape not in ((n,), (n, n)):
        raise ConfigError(f"{key}: expected a list of {n} (a diagonal) or an {n}x{n} list, got {value!r}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ConfigError(f"{key}: gains must be finite and >= 0, got {value!r}")
    return np.diag(a) if a.ndim == 1 else a


def _gain_set(cfg, name, n, feedback_scale, learning_scale):
    sets = _key(cfg, "gains.sets")
    custom = cfg["gains"].get("custom") or {}
    if name == "custom":
        base = sets.get("set1", {})
        spec = {f: base.get(f) if custom.get(f) is None else custom[f] for f in GAIN_FIELDS}
        prefix = "gains.custom"
    elif name in sets:
        spec, prefix = sets[name], f"gains.sets.{name}"
    else:
        raise ConfigError(f"gain_sets: unknown gain set {name!r}; expected one of {sorted(sets) + ['custom']}")
    mats = {f: _gain(spec.get(f), n, f"{prefix}.{f}") for f in GAIN_FIELDS}
    for f in ("Kp", "Kv"):
        mats[f] = mats[f] * feedback_scale
    for f in ("Lp", "Lv"):
        mats[f] = mats[f] * learning_scale
    return _ilc.Gains(**mats)


def _robot(cfg, n=3) -> tuple:
    radius = _number(cfg, "robot.radius", low=0.0, low_open=True)
    masses = _vector(cfg, "robot.masses", n)
    if np.any(masses <= 0):
        raise ConfigError(f"robot.masses: every mass must be > 0, got {masses.tolist()}")
    common = dict(
        gravity=_vector(cfg, "robot.gravity", 3),
        viscous=_vector(cfg, "robot.viscous", n, nonnegative=True),
        coulomb=_vector(cfg, "robot.coulomb", n, nonnegative=True),
    )
    robot = paper_robot(radius, masses=masses, **common)
    e_radius = _number(cfg, "estimate.radius", low=0.0, low_open=True)
    scale = _vector(cfg, "estimate.mass_scale", n)
    if np.any(scale <= 0):
        raise ConfigError(f"estimate.mass_scale: every factor must be > 0, got {scale.tolist()}")
    estimate = paper_estimate(e_radius, mass_scale=scale * masses / np.asarray((0.15, 0.5, 0.35)),
                              gravity=common["gravity"])
    return robot, estimate


def _check_finite(node, path=""):
    """Every number anywhere in the config must be finite."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key != "hydra":
                _check_finite(value, f"{path}.{key}" if path else str(key))
    elif isinstance(node, (list, tuple)):
        for i, value in enumerate(node):
            _check_finite(value, f"{path}[{i}]")
    elif isinstance(node, float) and not math.isfinite(node):
        raise ConfigError(f"{path}: NaN or inf is not allowed, got {node!r}")


def build_experiment(cfg: dict) -> Experiment:
    """Turn a resolved config (plain dict) into an :class:`Experiment`; raises ConfigError."""
    _check_finite(cfg)
    n = 3
    robot, estimate = _robot(cfg, n)
    T = _number(cfg, "sim.T", low=0.0, low_open=True)
    dt = _number(cfg, "sim.dt", low=0.0, low_open=True, high=T)
    substeps = _number(cfg, "sim.substeps", low=1, integer=True)
    dtype = _key(cfg, "sim.dtype")
    if dtype not in _ilc.DTYPES:
        raise ConfigError(f"sim.dtype: must be one of {list(_ilc.DTYPES)}, got {dtype!r}")
    eps = _number(cfg, "ilc.eps", low=0.0, low_open=True)
    mu = _number(cfg, "ilc.mu", low=0.0, low_open=True)
    max_iterations = _number(cfg, "ilc.max_iterations", low=1, integer=True)
    guard = _number(cfg, "ilc.divergence_guard", low=0.0, low_open=True)
    scale = _number(cfg, "disturbance.scale", low=0.0)
    fb = _number(cfg, "gains.feedback_scale", low=0.0) if "feedback_scale" in cfg["gains"] else 1.0
    lr = _number(cfg, "gains.learning_scale", low=0.0) if "learning_scale" in cfg["gains"] else 1.0

    algorithms = _key(cfg, "algorithms")
    if isinstance(algorithms, str):
        algorithms = [algorithms]
    if not algorithms:
        raise ConfigError("algorithms: must name at least one of bea, co, ilc")
    for a in algorithms:
        if a not in _ilc.ALGORITHMS:
            raise ConfigError(f"algorithms: unknown algorithm {a!r}; expected bea, co or ilc")

    bounds = cfg["ilc"].get("bounds")
    if bounds is not None:
        q_min = _vector(cfg, "ilc.bounds.q_min", n)
        q_max = _vector(cfg, "ilc.bounds.q_max", n)
        if np.any(q_min >= q_max):
            raise ConfigError(f"ilc.bounds: need q_min < q_max for every joint, got q_min={q_min.tolist()}, q_max={q_max.tolist()}")
        q0 = np.asarray(paper_desired(0.0)[0])
        if np.any(q0 <= q_min) or np.any(q0 >= q_max):
            raise ConfigError(f"ilc.bounds: q_d(0)={q0.tolist()} is not inside the box [{q_min.tolist()}, {q_max.tolist()}]")
        bounds = (q_min, q_max)

    grid = cfg.get("grid") or {}
    if grid.get("enabled"):
        runs = len(algorithms)
        for axis in ("x", "y"):
            runs *= _number(grid, f"{axis}.num", low=1, integer=True)
        try:  # before any per-run array is built
            check_memory(runs, int(round(T / dt)), n, max_iterations)
        except ValueError as err:
            raise ConfigError(f"grid: {err}") from None
        gains, labels, algos, axes = _grid_runs(cfg, grid, algorithms, n, fb, lr)
    else:
        names = _key(cfg, "gain_sets")
        if isinstance(names, str):
            names = [names]
        names = list(names)
        custom = cfg["gains"].get("custom") or {}
        if any(v is not None for v in custom.values()) and "custom" not in names:
            names.append("custom")
        if not names:
            raise ConfigError("gain_sets: must name at least one gain set")
        sets = {name: _gain_set(cfg, name, n, fb, lr) for name in names}
        labels = [name for name in names for _ in algorithms]
        algos = [a for _ in names for a in algorithms]
        gains = _ilc.stack_gains([sets[name] for name in labels], n)
        axes = None

    kwargs = dict(dt=dt, substeps=substeps, max_iterations=max_iterations, eps=eps, mu=mu,
                  bounds=bounds, disturbance_scale=scale, T=T, divergence_guard=guard, dtype=dtype)
    return Experiment(robot, estimate, gains, tuple(algos), tuple(labels), kwargs, axes)


def _grid_runs(cfg, grid, algorithms, n, fb, lr):
    base = _gain_set(cfg, grid.get("base", "set1"), n, fb, lr)
    axes = {}
    for axis in ("x", "y"):
        spec = grid.get(axis) or {}
        name = spec.get("name")
        if name not in GAIN_FIELDS:
            raise ConfigError(f"grid.{axis}.name: expected one of {list(GAIN_FIELDS)}, got {name!r}")
        num = _number(grid, f"{axis}.num", low=1, integer=True)
        start = _number(grid, f"{axis}.start", low=0.0)
        stop = _number(grid, f"{axis}.stop", low=0.0)
        axes[axis] = (name, np.linspace(start, stop, num))
    (xn, xs), (yn, ys) = axes["x"], axes["y"]
    if xn == yn:
        raise ConfigError(f"grid.y.name: must differ from grid.x.name, both are {xn!r}")
    runs, labels, algos, gx, gy = [], [], [], [], []
    for a in algorithms:
        for x in xs:
            for y in ys:
                g = base._replace(**{xn: x * np.eye(n), yn: y * np.eye(n)})
                runs.append(g)
                labels.append(f"{xn}={x:g},{yn}={y:g}")
                algos.append(a)
                gx.append(x)
                gy.append(y)
    info = dict(grid_x=np.asarray(gx), grid_y=np.asarray(gy),
                grid_x_name=np.asarray(xn), grid_y_name=np.asarray(yn))
    return _ilc.stack_gains(runs, n), labels, algos, info


class Progress:
    """A one-line progress bar over ILC iterations on stderr."""

    def __init__(self, total_iterations: int, stream=None, width: int = 24):
        self.total = total_iterations
        self.stream = stream or sys.stderr
        self.width = width

    def __call__(self, k, info):
        frac = (k + 1) / self.total
        done = int(self.width * frac)
        bar = "#" * done + "-" * (self.width - done)
        self.stream.write(
            f"\r[{bar}] iteration {k + 1}/{self.total}  runs finished {info['finished']}/{info['total']}"
            f"  worst max||e|| {info['worst_error']:.3g}   "
        )
        if info["finished"] == info["total"] or k + 1 == self.total:
            self.stream.write("\n")
        self.stream.flush()


def format_table(runs: list) -> str:
    """The comparison table: run, iterations (paper), cut trials, final errors."""
    head = f"{'run':>3}  {'algorithm':<9} {'gain set':<22} {'conv':<5} {'iters':>5} {'paper':>5} {'cuts':>5}   final max |e_i|"
    lines = [head, "-" * len(head)]
    for i, r in enumerate(runs):
        paper = r.get("paper_iterations")
        errs = ", ".join("nan" if e is None else f"{e:.2e}" for e in r["final_max_abs_error"])
        status = "yes" if r["converged"] else ("DIV" if r.get("diverged") else "no")
        lines.append(
            f"{i:>3}  {r['algorithm']:<9} {r['gain_set']:<22} {status:<5} {r['iterations']:>5} "
            f"{'-' if paper is None else paper:>5} {r['cut_trials']:>5}   ({errs})"
        )
    return "\n".join(lines)


def write_grid_csv(outdir: Path, summary: dict, arrays: dict) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf)
    xn, yn = str(arrays["grid_x_name"]), str(arrays["grid_y_name"])
    w.writerow([xn, yn, "algorithm", "converged", "diverged", "iterations", "cut_trials"])
    for b, r in enumerate(summary["runs"]):
        w.writerow([arrays["grid_x"][b], arrays["grid_y"][b], r["algorithm"], r["converged"],
                    r["diverged"], r["iterations"], r["cut_trials"]])
    return atomic_write_text(outdir / "grid.csv", buf.getvalue())


CHECKPOINT = "checkpoint.npz"
_NOT_FINGERPRINTED = ("output", "resume", "hydra")


def fingerprint(cfg: dict) -> str:
    """The part of a config that fixes the numbers (a checkpoint must match it)."""
    import json

    return json.dumps({k: v for k, v in cfg.items() if k not in _NOT_FINGERPRINTED}, sort_keys=True)


def _save_checkpoint(path: Path, state: dict, fp: str) -> None:
    buf = io.BytesIO()
    np.savez(buf, fingerprint=np.asarray(fp), **{k: np.asarray(v) for k, v in state.items()})
    atomic_write_bytes(path, buf.getvalue())


def _load_checkpoint(path: Path, fp: str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        state = {k: z[k] for k in z.files}
    if str(state.pop("fingerprint")) != fp:
        raise ConfigError(f"resume: {path} was written by a different config; "
                          "remove it or rerun with the config that wrote it")
    return state


def run_job(cfg: dict, outdir) -> dict:
    """Run one job from a resolved config dict into ``outdir``; returns the summary.

    After every finished iteration the loop state (u_k and the histories) is saved
    atomically to ``checkpoint.npz``. With ``resume=true`` a job whose results are
    complete is skipped, and an interrupted one continues from its checkpoint.
    """
    from ..model.contraction import contraction_factor
    from ..engine import run_ilc

    outdir = Path(outdir)
    exp = build_experiment(cfg)
    out = cfg.get("output", {})
    resume = bool(cfg.get("resume", False))
    if resume and (outdir / "summary.json").is_file():
        print(f"complete, skipped: {outdir}")
        return load(outdir).summary
    fp = fingerprint(cfg)
    ckpt = outdir / CHECKPOINT
    state = _load_checkpoint(ckpt, fp) if resume and ckpt.is_file() else None
    if state is not None:
        log.info("resuming %s at iteration %d", outdir, int(state["next_k"]))
    B = len(exp.algorithms)
    every = int(out.get("trajectory_every", 0) or 0) if B <= 64 else 0
    progress = Progress(exp.kwargs["max_iterations"]) if out.get("progress", True) else None
    save_every = int(out.get("checkpoint_every", 1) or 0)

    def checkpoint(s):
        if save_every and (int(s["next_k"]) % save_every == 0):
            _save_checkpoint(ckpt, s, fp)

    log.info("running %d runs (%s) at dt=%g, substeps=%d", B, ", ".join(sorted(set(exp.algorithms))),
             exp.kwargs["dt"], exp.kwargs["substeps"])
    outdir.mkdir(parents=True, exist_ok=True)
    result = run_ilc(exp.robot, exp.estimate, exp.gains, list(exp.algorithms),
                     save_trajectories=every, progress=progress, checkpoint=checkpoint,
                     resume_from=state, **exp.kwargs)
    rho = contraction_factor(exp.robot, exp.estimate) if out.get("rho", True) else float("nan")
    diverged = [i for i in range(B) if result.diverged[i]]
    summary = save_run(outdir, result, exp.gain_sets, rho=rho, config=cfg, extra_arrays=exp.grid,
                       extra_summary={"diverged_runs": diverged})
    data = load(outdir)
    if exp.grid is not None:
        write_grid_csv(outdir, summary, data.arrays)
    if out.get("figures", True):
        from ..plots import plot_all

        plot_all(dict(data.arrays), outdir)
    if ckpt.is_file():
        ckpt.unlink()  # the results are complete; summary.json marks them so
    if exp.grid is None or B <= 64:
        print(format_table(summary["runs"]))
    else:
        _print_grid_summary(summary)
    if diverged:
        print(f"diverged runs: {diverged} (their statistics stop at the divergence)")
    print(f"rho = {rho:.4f}; wall time of the engine call {result.wall_time:.1f} s; results in {outdir}")
    return summary


def _print_grid_summary(summary):
    runs = summary["runs"]
    for a in sorted({r["algorithm"] for r in runs}):
        sel = [r for r in runs if r["algorithm"] == a]
        conv = [r["iterations"] for r in sel if r["converged"]]
        best = min(conv) if conv else None
        print(f"{a}: {len(conv)}/{len(sel)} grid points converged; fewest iterations {best}")


class Interrupted(Exception):
    """SIGTERM or SIGINT: stop between writes (every file is complete or absent)."""


def _raise_interrupted(signum, frame):
    raise Interrupted(signal.Signals(signum).name)


def main(cfg) -> None:
    """Hydra task function (the config is converted once, here)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)  # no "no TPU" notes
    hc = HydraConfig.get()
    outdir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _raise_interrupted)
    plain = OmegaConf.to_container(cfg, resolve=True)
    try:
        run_job(plain, outdir)
    except ValueError as err:  # ConfigError, or the engine's own one-line checks (e.g. memory)
        print(f"error: {err}", file=sys.stderr)
        if not multirun:
            sys.exit(2)
        # In a sweep, a bad job is recorded and the others (and the aggregation) go on.
        atomic_write_text(outdir / "failed.json", json.dumps({"error": str(err)}))
    except Interrupted as err:
        print(f"\ninterrupted ({err}); finished iterations are in {outdir / CHECKPOINT}; "
              "rerun the same command with resume=true to continue", file=sys.stderr)
        sys.exit(128 + (15 if str(err) == "SIGTERM" else 2))


def cli(argv=None) -> None:
    """``python -m jilc [overrides]``: the Hydra app with conf/ and sweeps/ on its path."""
    import hydra

    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("hydra.searchpath") for a in argv):
        argv.append(f"hydra.searchpath=[file://{ROOT}]")
    sys.argv = [sys.argv[0]] + argv
    hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")(main)()


def aggregate_sweep(sweep_dir) -> Path | None:
    """Write ``sweep_summary.csv``: one row per run of every finished job under sweep_dir."""
    sweep_dir = Path(sweep_dir)
    rows = []
    for job in find_runs(sweep_dir):
        try:
            data = load(job)
        except (OSError, ValueError) as err:  # a broken job does not stop the aggregation
            log.warning("skipping %s: %s", job, err)
            continue
        cfg = data.summary.get("config", {})
        sim, ilc_cfg = cfg.get("sim", {}), cfg.get("ilc", {})
        for i, r in enumerate(data.runs):
            e = (r["final_max_abs_error"] + [None] * 3)[:3]
            rows.append({
                "job": str(job.relative_to(sweep_dir)), "run": i, "algorithm": r["algorithm"],
                "gain_set": r["gain_set"], "dt": sim.get("dt"), "substeps": sim.get("substeps"),
                "eps": r.get("eps"), "mu": r.get("mu"), "disturbance_scale": r.get("disturbance_scale"),
                "estimate_mass_scale": cfg.get("estimate", {}).get("mass_scale"),
                "feedback_scale": cfg.get("gains", {}).get("feedback_scale"),
                "learning_scale": cfg.get("gains", {}).get("learning_scale"),
                "max_iterations": ilc_cfg.get("max_iterations"),
                "converged": r["converged"], "diverged": r["diverged"], "iterations": r["iterations"],
                "paper_iterations": PAPER_ITERATIONS.get((r["gain_set"], r["algorithm"])),
                "cut_trials": r["cut_trials"], "final_e1": e[0], "final_e2": e[1], "final_e3": e[2],
                "rho": data.summary.get("rho"), "wall_time_s": data.summary.get("wall_time_s"),
            })
    for failed in sorted(sweep_dir.rglob("failed.json")):
        try:
            error = json.loads(failed.read_text()).get("error")
        except (OSError, ValueError) as err:
            error = f"unreadable failed.json: {err}"
        rows.append({"job": str(failed.parent.relative_to(sweep_dir)), "status": "failed", "error": error})
    if not rows:
        return None
    fields = []
    for row in rows:
        row.setdefault("status", "ok")
        fields += [k for k in row if k not in fields]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, restval="")
    w.writeheader()
    w.writerows(rows)
    return atomic_write_text(sweep_dir / "sweep_summary.csv", buf.getvalue())


try:  # the sweep callback is only needed (and importable) where Hydra is
    from hydra.experimental.callback import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object


class AggregateSweep(_Callback):
    """Hydra callback: after a multirun, aggregate its jobs into sweep_summary.csv."""

    def on_multirun_end(self, config, **kwargs) -> None:
        path = aggregate_sweep(config.hydra.sweep.dir)
        if path is not None:
            print(f"sweep summary: {path}")
