"""``python -m jilc.bench``: measured throughput, compile time and memory of the engine.

A trial-step is one sample of one run (one RK4 step when substeps = 1). Every
timing is taken after a warm-up call (compile excluded, reported separately) as the
best of ``--repeat`` calls of ``--iterations`` consecutive batched ILC iterations
(trial + learning update; default 1), or of as many calls as fill one second when
a call is short. The batch mixes BEA and CO
runs of the paper's gain sets on the paper arm. The NumPy reference is timed on
1000 samples (best of 3) at batch <= 64, on 20 samples (once) at larger batches.

In the same process the bench times two peers of one ILC iteration, written without
jilc as a user who wants speed would (:mod:`jilc.bench.peers`), on the same batch, dt,
gains mix and eps: a batch-vectorised NumPy port (``numpy-batch``, timed on a prefix
of at most ``--numpy-peer-samples`` samples and extrapolated per trial-step; the row
gives ``samples`` and ``extrapolated``) and a Numba port (``numba``, compile excluded;
the optional extra ``pip install -e '.[bench]'``), at every ``--batch`` size and for
the single run at ``--single-dt``. Every ``jax`` row gets ``ratio_numba`` and
``ratio_numpy_batch``: its trial-steps/s over the peer's of the same batch and dt.

    python -m jilc.bench                      # the default suite
    python -m jilc.bench --batch 1024 --dt 1e-3 --json
    python -m jilc.bench --user grid calibration sweep --json   # with the user-level rows (jilc.bench.user)
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time

import numpy as np


def _release_memory() -> None:
    """Between rows: drop the compiled programs and the arrays no row holds, and hand
    the freed heap back to the system (glibc keeps large freed blocks for reuse, so
    one row's buffers would otherwise stay resident under the next row's)."""
    import ctypes
    import gc

    import jax

    jax.clear_caches()
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to trim
        pass


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_runs(B: int):
    import jilc

    names = ("set1", "set2", "set3")
    gains = jilc.stack_gains([jilc.paper_gains(names[b % 3]) for b in range(B)])
    algos = ["bea" if b % 2 == 0 else "co" for b in range(B)]
    return gains, algos


def _variant_models(B: int):
    """B model variants: per-run link radius of the true robot and per-link estimate errors
    (the calibration's batches: every robot and estimate field but the axes per run)."""
    from jilc.model.robot import paper_robot, stack_robots
    from jilc.model.variants import with_link_errors

    rng = np.random.default_rng(0)
    robots = stack_robots([paper_robot(r) for r in rng.uniform(0.01, 0.05, B)])
    f = lambda: np.exp(rng.normal(0.0, 0.3, (B, 3)))
    return robots, with_link_errors(robots, f(), rng.uniform(0.8, 1.2, (B, 3)), f())


def _ur5_batch(B: int) -> tuple:
    """The ``+experiment=ur5_sines`` preset's arm (n = 6, the Cholesky path), estimate,
    reference and disturbance; its gain sets and algorithms cycled over B runs."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import jilc
    from jilc.app.experiment import build_experiment
    from jilc.app.paths import CONFIG_DIR, ROOT

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["+experiment=ur5_sines", f"hydra.searchpath=[file://{ROOT}]"])
    exp = build_experiment(OmegaConf.to_container(cfg, resolve=True))
    runs = [b % exp.batch for b in range(B)]
    gains = jilc.stack_gains([jilc.Gains(*[np.asarray(x)[r] for x in exp.gains]) for r in runs])
    kwargs = {k: exp.kwargs[k] for k in ("reference", "disturbance", "disturbance_placement") if k in exp.kwargs}
    return exp.robot, exp.estimate, gains, [exp.algorithms[r] for r in runs], kwargs


def uncut_batch(B: int, dt: float, substeps: int = 1, dtype: str = "float64", variants: bool = False,
                arm: str = "paper"):
    """The bench's prepared batch of B runs (:func:`bench_runs`'s gains and algorithms; the
    paper arm, its model variants, or the UR5 arm), with eps (and so the CO box) so
    wide that no trial is cut: every run computes all N + 1 samples, and the trial's
    early termination cannot inflate the count."""
    import jilc
    from jilc.engine.batch import prepare

    extra = {}
    if arm == "ur5":
        robot, estimate, gains, algos, extra = _ur5_batch(B)
    else:
        robot, estimate = _variant_models(B) if variants else (jilc.paper_robot(), jilc.paper_estimate())
        gains, algos = bench_runs(B)
    return prepare(robot, estimate, gains, algos, dt=dt, substeps=substeps, eps=1e3, dtype=dtype,
                   co_margin=1e3, **extra)


def bench_jax(B: int, dt: float, substeps: int = 1, repeat: int = 3, devices: int | None = None,
              dtype: str = "float64", iterations: int = 1, variants: bool = False,
              pipeline: int | None = None, arm: str = "paper") -> dict:
    """Time batched ILC iterations of B runs; returns a result row.

    Each repeat runs ``iterations`` consecutive iterations from u_0 = 0, feeding
    u_{k+1} back as the next u_k; the row reports the best repeat's mean seconds per
    iteration. The batch runs as the planner (:func:`jilc.engine.planner.plan`) has
    run_ilc run it in lockstep: sharded over its devices with one trial per call
    (recording positions on device where run_ilc does), or ``pipeline`` trials per
    call on one device (default the planner's width; a row on several devices runs one
    trial per call whatever ``pipeline`` asks), each call counting as that many
    iterations (a repeat then runs at least one call).
    """
    import jax

    from jilc.engine import planner
    from jilc.engine.executors import Lockstep, Pipelined
    from jilc.engine.iteration import batched_iteration
    from jilc.engine.options import RunOptions
    from jilc.engine.parallel import DeviceLayout
    from jilc.engine.pipeline import pipelined_iterations

    batch = uncut_batch(B, dt, substeps=substeps, dtype=dtype, variants=variants, arm=arm)
    st = batch.st
    N = st.N
    machine = planner.Machine.current()
    # run_ilc pipelines only on one device; a sharded row runs one trial per call
    asked = pipeline if planner.shards(B, devices, machine) == 1 else None
    executor = planner.plan(batch, RunOptions(devices=devices, pipeline=asked, schedule="lockstep"), machine)
    if not isinstance(executor, (Lockstep, Pipelined)):
        raise RuntimeError(f"bench: {B} runs at dt={dt:g} do not fit in one call ({executor!r})")
    P = executor.width if isinstance(executor, Pipelined) else 1
    record = isinstance(executor, Lockstep) and executor.record
    place = DeviceLayout(B, getattr(executor, "shards", 1), itemsize=np.dtype(dtype).itemsize)
    p = place.put_tree(batch.p)
    active = place.put(np.ones((B,), bool), fill=False)
    calls = max(1, math.ceil(iterations / P))

    def fresh_u():
        return tuple(place.zeros((st.samples, B), dtype) for _ in range(st.n))

    t0 = time.perf_counter()
    if P > 1:  # no run stops: every call's P trials are all counted
        compiled = pipelined_iterations.lower(st, P, p, fresh_u(), active, 2 ** 30).compile()
        call = lambda u, q: compiled(p, u, active, 2 ** 30)
    elif record:  # the positions recorded into the previous call's (donated), as run_ilc's lockstep does
        compiled = batched_iteration.lower(st, p, fresh_u(), active, False, record=True, q_base=fresh_u(),
                                           mesh=place.mesh).compile()
        call = lambda u, q: compiled(p, u, active, False, q_base=q)
    else:
        compiled = batched_iteration.lower(st, p, fresh_u(), active, False, mesh=place.mesh).compile()
        call = lambda u, q: compiled(p, u, active, False)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = call(fresh_u(), fresh_u() if record else None)
    jax.block_until_ready(out)
    # short calls are repeated for at least a second in all (best of them is kept)
    repeat = max(repeat, min(50, math.ceil(1.0 / max(time.perf_counter() - t0, 1e-3))))
    best, j_stars = math.inf, [out[1].j_star]
    for _ in range(repeat):
        del out  # the previous u_{k+1}: one feed-forward at a time, as in run_ilc
        u, q = fresh_u(), fresh_u() if record else None
        jax.block_until_ready((u, q))
        t0 = time.perf_counter()
        for _ in range(calls):
            out = call(u, q)
            u = out[0]  # u_{k+1} is the next trial's u_k (the old one was donated)
            q = out[3] if record else None
            j_stars.append(out[1].j_star)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / (calls * P))
    del out, u, q
    cut = max(int(np.sum(place.take(j) != N + 1)) for j in j_stars)
    if cut:
        raise RuntimeError(f"bench: {cut} of {B} trials were cut; the count would be wrong")
    steps = B * (N + 1)
    impl = "jax-variants" if variants else ("jax-ur5" if arm == "ur5" else "jax")
    return dict(impl=impl, batch=B, n=st.n, dt=dt, substeps=substeps, dtype=dtype,
                devices=place.devices, trial_steps_per_s=steps / best,
                s_per_iteration=best, compile_s=compile_s, iterations=calls * P, pipeline=P, record=record)


def bench_forward_dynamics(B: int = 1024, repeat: int = 20) -> float:
    """Seconds of one jitted ``forward_dynamics`` call batched over B random states."""
    import jax

    import jilc

    robot = jilc.paper_robot()
    rng = np.random.default_rng(0)
    q, qd, tau = (rng.normal(size=(B, 3)) for _ in range(3))
    f = jax.jit(lambda q, qd, tau: jilc.forward_dynamics(robot, q, qd, tau))
    jax.block_until_ready(f(q, qd, tau))
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(q, qd, tau))
        best = min(best, time.perf_counter() - t0)
    return best


def bench_numpy(B: int, dt: float, samples: int = 200, repeat: int = 1) -> dict:
    """The plain NumPy reference: B single runs of a ``samples``-long trial (best of ``repeat``)."""
    import jilc
    from jilc.bench import numpy_ref as nr

    robot, estimate = jilc.paper_robot(), jilc.paper_estimate()
    gains, algos = bench_runs(B)
    u = np.zeros((samples + 1, 3))
    elapsed = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for b in range(B):
            g = [getattr(gains, f)[b] for f in ("Kp", "Kv", "Lp", "Lv")]
            nr.trial(robot, estimate, *g, u, dt_eff=dt, N=samples, algorithm=algos[b], eps=1e9)
        elapsed = min(elapsed, time.perf_counter() - t0)
    return dict(impl="numpy", batch=B, dt=dt, substeps=1, dtype="float64", devices=1,
                trial_steps_per_s=B * (samples + 1) / elapsed,
                s_per_iteration=elapsed * (round(2 * math.pi / dt) + 1) / (samples + 1),
                compile_s=0.0)



# The NumPy peer is timed on max(100, NUMPY_PEER_STEPS / B) samples at most (and at most
# --numpy-peer-samples): a prefix of the trial at large batches, extrapolated.
NUMPY_PEER_STEPS = 200_000


def _peer_problem(B: int, dt: float, substeps: int = 1, samples: int | None = None):
    """The peers' batch of the bench (paper arm, BEA/CO of the three gain sets, eps = 1e3,
    so no trial is cut) on the first ``samples`` samples of the grid (all by default)."""
    import jilc
    from jilc.bench.peers import problem

    gains, algos = bench_runs(B)
    N = int(round(2 * math.pi / dt))
    dt_eff = 2 * math.pi / N
    prefix = samples is not None and samples < N
    T = samples * dt_eff if prefix else 2 * math.pi
    pr = problem(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dt=dt_eff, T=T, substeps=substeps,
                 eps=1e3)
    return pr, N


def blas_threads():
    """Threads of NumPy's OpenBLAS (the NumPy peer's one matrix product per stage), or None."""
    import ctypes
    import glob
    import os

    for lib in glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*")):
        for name in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                     "openblas_get_num_threads64_", "openblas_get_num_threads"):
            try:
                return int(getattr(ctypes.CDLL(lib), name)())
            except (OSError, AttributeError):
                continue
    return None


def peer_settings() -> dict:
    """Threads and versions of the peers (numba: one worker thread per core by default)."""
    from jilc.bench.peers import numba_loop

    out = {"numpy_batch": {"numpy": np.__version__, "blas_threads": blas_threads(),
                           "note": "elementwise ufuncs on one thread; one (16, 11) x (11, B) BLAS product per stage"},
           "numba": {"available": numba_loop.AVAILABLE}}
    if numba_loop.AVAILABLE:
        import numba

        out["numba"].update(version=numba.__version__, threads=numba_loop.threads(),
                            fastmath=sorted(numba_loop.FASTMATH))
    else:
        out["numba"]["install"] = numba_loop.INSTALL
    return out


def bench_peer(impl: str, B: int, dt: float, substeps: int = 1, repeat: int = 3,
               samples: int | None = None) -> dict:
    """Time one ILC iteration of a peer (``numba`` or ``numpy-batch``) on B runs; a result row.

    The Numba peer is compiled on a small batch first (``compile_s``) and warmed up on
    the real one; the NumPy peer, timed on ``samples`` samples, is extrapolated to the
    whole trial per trial-step (no trial is cut, so every sample costs the same).
    """
    from jilc.bench.peers import numba_loop, numpy_batch

    mod = numba_loop if impl == "numba" else numpy_batch
    compile_s = 0.0
    if impl == "numba":
        warm, _ = _peer_problem(2, 0.01, substeps, samples=10)
        t0 = time.perf_counter()
        mod.iteration(warm, np.zeros((2, warm.N + 1, 3)))
        compile_s = time.perf_counter() - t0
    pr, N = _peer_problem(B, dt, substeps, samples)
    u = np.zeros((B, pr.N + 1, 3))
    t0 = time.perf_counter()
    out = mod.iteration(pr, u)
    first = time.perf_counter() - t0
    calls = max(repeat, min(50, math.ceil(1.0 / max(first, 1e-3))))
    best = math.inf if impl == "numba" else first  # numba: the first call was the warm-up
    spent = 0.0
    for _ in range(calls - (impl != "numba")):
        if spent > 5.0 and best < math.inf:
            break  # long calls: a few are enough
        t0 = time.perf_counter()
        out = mod.iteration(pr, u)
        elapsed = time.perf_counter() - t0
        best, spent = min(best, elapsed), spent + elapsed
    if np.any(out.j_star != pr.N + 1):
        raise RuntimeError(f"bench: {int(np.sum(out.j_star != pr.N + 1))} of {B} {impl} trials were cut")
    steps = B * (pr.N + 1)
    threads = min(B, numba_loop.threads()) if impl == "numba" else 1
    return dict(impl=impl, batch=B, dt=dt, substeps=substeps, dtype="float64", devices=1, threads=threads,
                trial_steps_per_s=steps / best, s_per_iteration=best * (N + 1) / (pr.N + 1),
                compile_s=compile_s, samples=pr.N + 1, extrapolated=pr.N < N)


def numpy_peer_samples(B: int, dt: float, cap: int = 2000) -> int:
    """Samples the NumPy peer is timed on: min(N, cap, max(100, NUMPY_PEER_STEPS / B))."""
    N = int(round(2 * math.pi / dt))
    return min(N, cap, max(100, math.ceil(NUMPY_PEER_STEPS / B)))


PEER_RATIOS = {"numba": "ratio_numba", "numpy-batch": "ratio_numpy_batch"}


def add_peer_ratios(results: list) -> None:
    """Each ``jax`` row's trial-steps/s over the peers' of the same batch, dt and substeps
    (None where the peer was not timed)."""
    for r in results:
        if r["impl"] != "jax":
            continue
        for impl, key in PEER_RATIOS.items():
            peer = next((p for p in results if p["impl"] == impl and p["batch"] == r["batch"]
                         and p["dt"] == r["dt"] and p["substeps"] == r["substeps"]), None)
            r[key] = r["trial_steps_per_s"] / peer["trial_steps_per_s"] if peer else None


def paper_table(dt: float, dtype: str = "float64") -> dict:
    """End-to-end seconds of the paper's six runs to convergence, compile included."""
    import jilc

    gains = jilc.stack_gains([jilc.paper_gains(s) for s in ("set1", "set2", "set3") for _ in range(2)])
    t0 = time.perf_counter()
    res = jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), gains, ["bea", "co"] * 3, dt=dt,
                       dtype=dtype)
    elapsed = time.perf_counter() - t0
    print(f"paper table at dt={dt:g} {dtype}: iterations {res.iterations.tolist()}, cut trials "
          f"{res.cut_trials.tolist()}, converged {res.converged.tolist()}, {elapsed:.1f} s", file=sys.stderr)
    return dict(dt=dt, dtype=dtype, seconds=elapsed, iterations=res.iterations.tolist(),
                cut_trials=res.cut_trials.tolist(), converged=res.converged.tolist())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jilc.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="*", default=[1, 64, 1024, 4096])
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--substeps", type=int, default=1)
    from jilc.engine.batch import DTYPES
    from jilc.engine.thresholds import PIPELINE_BATCH, PIPELINE_RUNS

    parser.add_argument("--dtype", nargs="*", default=["float64"], choices=DTYPES,
                        help="precisions of the JAX throughput rows (the NumPy reference is float64)")
    parser.add_argument("--single-dt", type=float, default=1e-5,
                        help="dt of the one-run seconds-per-iteration measurement (0 skips it)")
    parser.add_argument("--paper-dt", type=float, default=1e-5,
                        help="dt of the end-to-end paper table (0 skips it)")
    parser.add_argument("--numpy-batch", type=int, nargs="*", default=[1, 1024])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=1,
                        help="consecutive ILC iterations timed per repeat (u fed back); per-iteration mean")
    parser.add_argument("--devices", type=int, nargs="*", default=None,
                        help="device counts to compare (default: automatic per batch size; "
                             "the largest batch is also run on 1 device when more are available)")
    parser.add_argument("--variant-batch", type=int, nargs="*", default=[1024],
                        help="batches of model variants (per-run robot and estimate parameters) to time "
                             "beside the folded fixed-robot path")
    parser.add_argument("--peers", nargs="*", default=list(PEER_RATIOS), choices=list(PEER_RATIOS),
                        help="peers timed at every --batch and the --single-dt run (none: skip them)")
    parser.add_argument("--peer-max-batch", type=int, default=1024,
                        help="the peers are timed at the --batch sizes up to this one (the Numba peer's "
                             "two feed-forwards at batch 4096 alone take 1.2 GB)")
    parser.add_argument("--numpy-peer-samples", type=int, default=2000,
                        help="the NumPy peer is timed on min(this, max(100, "
                             f"{NUMPY_PEER_STEPS} / B)) samples, extrapolated per trial-step")
    parser.add_argument("--pipeline", type=int, default=None,
                        help=f"trials per compiled call of the rows on one device (default: run_ilc's choice, "
                             f"{PIPELINE_RUNS} // B for batches of <= {PIPELINE_BATCH} runs; 1: one trial per call); "
                             "rows on several devices run one trial per call")
    parser.add_argument("--ur5-batch", type=int, nargs="*", default=[6],
                        help="batches of the +experiment=ur5_sines arm (n = 6; needs .[robots])")
    parser.add_argument("--user", nargs="*", default=[], choices=["grid", "calibration", "sweep"],
                        help="user-level rows (jilc.bench.user: the jobs end to end, each in a fresh process) "
                             "added to the JSON as its 'user' list")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    import jax

    import jilc
    from jilc.engine.runtime import small_loop_bytes

    jilc.use_host_devices()  # the bench's own process: one device per core, one-kernel small loops, float64
    jax.config.update("jax_enable_x64", True)

    fd_s = bench_forward_dynamics(1024)
    print(f"forward_dynamics over 1024 states: {fd_s * 1e6:.1f} us per call", file=sys.stderr)
    results = []

    def record(row):  # each row with the process's peak RSS so far (after the row)
        row["peak_rss_mb_so_far"] = _peak_rss_mb()
        results.append(row)
        _release_memory()

    for B in args.batch:
        counts = args.devices or [None]
        if args.devices is None and B == max(args.batch) and len(jax.devices()) > 1 and B >= 64:
            counts = [1, None]
        for devices, dtype in [(d, t) for t in args.dtype for d in counts]:
            row = bench_jax(B, args.dt, args.substeps, args.repeat, devices, dtype, args.iterations,
                            pipeline=args.pipeline)
            record(row)
            print(f"jax   B={B:5d} dt={args.dt:g} substeps={args.substeps} {dtype} devices={row['devices']}: "
                  f"{row['trial_steps_per_s']:.3e} trial-steps/s, {row['s_per_iteration']:.3f} s/iteration, "
                  f"compile {row['compile_s']:.1f} s" + (f", {row['pipeline']} trials per call" if row["pipeline"] > 1
                                                         else ""), file=sys.stderr)
    for B in args.ur5_batch:
        row = bench_jax(B, args.dt, args.substeps, args.repeat, None, "float64", args.iterations,
                        pipeline=args.pipeline, arm="ur5")
        record(row)
        print(f"jax   B={B:5d} UR5 arm n={row['n']} devices={row['devices']}: {row['trial_steps_per_s']:.3e} "
              f"trial-steps/s, {row['s_per_iteration']:.3f} s/iteration, compile {row['compile_s']:.1f} s",
              file=sys.stderr)
    for B in args.variant_batch:
        row = bench_jax(B, args.dt, args.substeps, args.repeat, None, "float64", args.iterations, variants=True,
                        pipeline=args.pipeline)
        record(row)
        fixed = next((r for r in results if r["impl"] == "jax" and r["batch"] == B and r["dtype"] == "float64"
                      and r["devices"] == row["devices"]), None)
        ratio = f", {row['trial_steps_per_s'] / fixed['trial_steps_per_s']:.2f}x the folded path" if fixed else ""
        print(f"jax   B={B:5d} model variants devices={row['devices']}: {row['trial_steps_per_s']:.3e} "
              f"trial-steps/s, compile {row['compile_s']:.1f} s{ratio}", file=sys.stderr)
    if args.single_dt:
        row = bench_jax(1, args.single_dt, 1, max(1, args.repeat - 1), iterations=args.iterations,
                        pipeline=args.pipeline)
        record(row)
        print(f"jax   B=1 dt={args.single_dt:g}: {row['s_per_iteration']:.3f} s per ILC iteration",
              file=sys.stderr)
    for B in args.numpy_batch:
        row = bench_numpy(B, args.dt, samples=1000 if B <= 64 else 20, repeat=3 if B <= 64 else 1)
        record(row)
        jax_row = max((r for r in results if r["impl"] == "jax" and r["batch"] == B
                       and r["dt"] == args.dt and r["dtype"] == "float64"),
                      key=lambda r: r["trial_steps_per_s"], default=None)
        ratio = f", jax/numpy = {jax_row['trial_steps_per_s'] / row['trial_steps_per_s']:.0f}x" if jax_row else ""
        print(f"numpy B={B:5d}: {row['trial_steps_per_s']:.3e} trial-steps/s{ratio}", file=sys.stderr)
    peers = peer_settings()
    if "numba" in args.peers and not peers["numba"]["available"]:
        print(f"numba peer: unavailable (numba is not installed: {peers['numba']['install']})", file=sys.stderr)
    cases = ([(B, args.dt, args.substeps) for B in args.batch if B <= args.peer_max_batch]
             + ([(1, args.single_dt, 1)] if args.single_dt else []))
    for impl in args.peers:
        if impl == "numba" and not peers["numba"]["available"]:
            continue
        for B, dt, substeps in cases:
            samples = numpy_peer_samples(B, dt, args.numpy_peer_samples) if impl == "numpy-batch" else None
            row = bench_peer(impl, B, dt, substeps, args.repeat, samples)
            record(row)
            jax_row = next((r for r in results if r["impl"] == "jax" and r["batch"] == B and r["dt"] == dt
                            and r["dtype"] == "float64" and r["substeps"] == substeps), None)
            ratio = f", jax/{impl} = {jax_row['trial_steps_per_s'] / row['trial_steps_per_s']:.3g}x" if jax_row else ""
            where = f" (timed on {row['samples']} samples, extrapolated)" if row["extrapolated"] else ""
            print(f"{impl} B={B:5d} dt={dt:g} threads={row['threads']}: {row['trial_steps_per_s']:.3e} "
                  f"trial-steps/s, {row['s_per_iteration']:.3f} s/iteration{where}"
                  + (f", compile {row['compile_s']:.1f} s" if impl == "numba" else "") + ratio, file=sys.stderr)
    add_peer_ratios(results)
    tables = [paper_table(args.paper_dt, dtype) for dtype in args.dtype] if args.paper_dt else []
    paper_s = next((t["seconds"] for t in tables if t["dtype"] == "float64"), None)
    out = {"results": results, "paper_table_s": paper_s, "paper_table": tables, "peers": peers,
           "peak_rss_mb": _peak_rss_mb(), "forward_dynamics_1024_s": fd_s,
           "small_loop_bytes": small_loop_bytes()}
    if args.user:
        from .user import user_rows

        out["user"] = user_rows(args.user)
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
