"""``python -m jilc.bench --real-arm``: the real arm's options on against off, same run.

The batch is the bench's (:func:`jilc.bench.throughput.uncut_batch`: the paper's gain
sets, BEA and CO, eps so wide that no trial is cut; on one device, its share padded
against 4K aliasing as ``run_ilc`` pads it, :class:`jilc.engine.parallel.DeviceLayout`) with the options of one
*variant* (:data:`VARIANTS`) added to :func:`jilc.engine.batch.prepare`: ``off`` (the
paper's ideal arm), each option alone, and ``all`` (an encoder with noise and
quantisation, a torque limit, a digital controller with its zero-order hold and an
input delay). Each variant is compiled (excluded from the timing, reported), warmed
up, and timed as the best of ``repeat`` calls of one batched ILC iteration from
u_0 = 0 (trial and learning update, one trial per call on one device, as run_ilc
runs a batch with draws); the calls of the variants alternate in rounds in one
process, so their ratios to ``off`` (``ratio_off``) are of the same load. A trial-step is one sample of one run.

The speed of a large one-device batch depends on where its buffers fall in the
process's heap (docs/performance.md), and a process keeps its layout: one process's
ratios can be far from another's, each compiled program landing in a fast or a slow
layout. ``--processes K`` runs the bench in K fresh processes one after the other and
reports each variant's best throughput over them (:func:`best_rows`: the best call
of all the processes, as within one process), each process's rows beside it.
"""

from __future__ import annotations

import math
import time

import numpy as np

__all__ = ["VARIANTS", "options", "bench_real_arm", "summary", "best_rows"]

# the options of each variant; ``all`` is what the guard compares with ``off``
SIGMA = 1e-4  # [rad] the encoder's noise
QUANTUM = 1e-5  # [rad] its resolution
LIMIT = (1.0, 4.0, 1.0)  # [N m] the robust preset's binding limit (docs/robust.md)
PERIOD = 2  # control period [samples]
DELAY = 1  # input delay [control samples]
VARIANTS = ("off", "encoder", "noise", "quantisation", "torque_limit", "zoh", "delay", "all")


def options(variant: str, dt: float, T: float = 2.0 * math.pi) -> dict:
    """The :func:`jilc.engine.batch.prepare` options of ``variant`` at step ``dt`` (the
    control period a multiple of the effective step T / round(T / dt))."""
    dt = T / round(T / dt)
    encoder = dict(sensor="encoder")
    table = dict(
        off={},
        encoder=encoder,  # positions only, sigma = 0: the draws and the update after the trial
        noise={**encoder, "sensor_sigma": SIGMA},
        quantisation={**encoder, "sensor_quantum": QUANTUM},
        torque_limit=dict(torque_limit=list(LIMIT)),
        zoh=dict(control_period=PERIOD * dt),
        delay=dict(control_period=PERIOD * dt, input_delay=DELAY),
    )
    table["all"] = {**table["noise"], **table["quantisation"], **table["torque_limit"], **table["delay"]}
    if variant not in table:
        raise ValueError(f"variant: unknown name {variant!r}; expected one of {list(VARIANTS)}")
    return table[variant]


class _Variant:
    """One variant's compiled iteration, ready to time (see :func:`bench_real_arm`)."""

    def __init__(self, variant: str, B: int, dt: float):
        import jax
        import jax.numpy as jnp

        import jilc
        from jilc.engine.batch import prepare
        from jilc.engine.iteration import batched_iteration

        from .throughput import bench_runs

        from jilc.engine.parallel import DeviceLayout

        gains, algos = bench_runs(B)
        batch = prepare(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dt=dt, eps=1e3, co_margin=1e3,
                        **options(variant, dt))
        # one device's share as run_ilc lays it out: padded against 4K aliasing
        self.place = DeviceLayout(B, 1, itemsize=np.dtype(batch.st.dtype).itemsize)
        self.variant, self.B, self.dt, self.st, self.p = variant, B, dt, batch.st, self.place.put_tree(batch.p)
        self.active = self.place.put(np.ones((B,), bool), fill=False)
        self.trial = self.place.put(np.zeros((B,), np.int32)) if self.st.draws else None
        t0 = time.perf_counter()
        self.compiled = batched_iteration.lower(self.st, self.p, self.fresh_u(), self.active, False,
                                                trial=self.trial).compile()
        self.compile_s = time.perf_counter() - t0
        self.calls, self.best, self.stats = 0, math.inf, None
        jax.block_until_ready(self.call())  # the warm-up

    def fresh_u(self):
        return tuple(self.place.zeros((self.st.samples, self.B), self.st.dtype) for _ in range(self.st.n))

    def call(self):
        """One iteration from u_0 = 0 (trial index = the number of calls so far)."""
        trial = None if self.trial is None else self.trial + self.calls
        self.calls += 1
        out = self.compiled(self.p, self.fresh_u(), self.active, False, trial=trial)
        self.stats = out[1]
        return out

    def timed(self) -> float:
        import jax

        u = self.fresh_u()
        jax.block_until_ready(u)
        del u
        t0 = time.perf_counter()
        jax.block_until_ready(self.call())
        self.best = min(self.best, time.perf_counter() - t0)
        return self.best

    def row(self) -> dict:
        st, stats, take = self.st, self.stats, self.place.take
        cut = int(np.sum(take(stats.j_star) != st.N + 1))
        if cut:
            raise RuntimeError(f"bench: {cut} of {self.B} trials of variant {self.variant!r} were cut; "
                               "the count would be wrong")
        saturated = float(np.mean(take(stats.saturated))) / (st.N + 1) if st.actuator.limits else 0.0
        return dict(variant=self.variant, batch=self.B, padded=self.place.padded, dt=self.dt, N=st.N,
                    trial_steps_per_s=self.B * (st.N + 1) / self.best, s_per_iteration=self.best,
                    compile_s=self.compile_s, saturated_fraction=saturated,
                    options=dict(options(self.variant, self.dt)))


def bench_real_arm(B: int = 1024, dt: float = 1e-3, repeat: int = 3, variants=VARIANTS) -> list:
    """The rows of ``variants`` (``off`` first), each with its ratio to ``off``.

    Every variant is compiled and warmed up first; then ``repeat`` rounds time one
    iteration of each variant in turn (``off`` first in each round), and a variant's
    time is its best round: a change of the machine's load during the bench falls
    on every variant alike.
    """
    names = ["off"] + [v for v in variants if v != "off"]
    built = [_Variant(v, B, dt) for v in names]
    for _ in range(repeat):
        for v in built:
            v.timed()
    rows = [v.row() for v in built]
    off = rows[0]["trial_steps_per_s"]
    for r in rows:
        r["ratio_off"] = r["trial_steps_per_s"] / off
    return rows


def summary(rows: list) -> dict:
    """The guard's numbers of the rows: the ratio of ``all`` to ``off``."""
    by = {r["variant"]: r for r in rows}
    return dict(batch=rows[0]["batch"], dt=rows[0]["dt"],
                off=by["off"]["trial_steps_per_s"],
                all=by["all"]["trial_steps_per_s"] if "all" in by else None,
                ratio=by["all"]["ratio_off"] if "all" in by else None)


def best_rows(runs: list) -> list:
    """The rows of several processes' runs (each a list of rows of the same variants):
    per variant the best trial-steps/s (and s/iteration) over the processes, its ratio
    to off's best; the other fields from the first process."""
    out = []
    for rows in zip(*runs):
        assert len({r["variant"] for r in rows}) == 1, [r["variant"] for r in rows]
        out.append({**rows[0], "trial_steps_per_s": max(r["trial_steps_per_s"] for r in rows),
                    "s_per_iteration": min(r["s_per_iteration"] for r in rows)})
    for r in out:
        r["ratio_off"] = r["trial_steps_per_s"] / out[0]["trial_steps_per_s"]
    return out


def _in_processes(argv: list, k: int) -> dict:
    """The bench of ``argv`` (without --processes) in ``k`` fresh processes, one after the other."""
    import json
    import subprocess
    import sys

    runs = []
    for _ in range(k):
        done = subprocess.run([sys.executable, "-m", "jilc.bench", *argv, "--json"], capture_output=True, text=True)
        if done.returncode:
            last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RuntimeError(f"bench --real-arm: a process failed: {last}")
        runs.append(json.loads(done.stdout.strip().splitlines()[-1])["real_arm"])
    rows = best_rows(runs)
    return {"real_arm": rows, "summary": summary(rows), "processes": [
        {"real_arm": r, "summary": summary(r)} for r in runs]}


def main(argv=None) -> int:
    """``python -m jilc.bench --real-arm [--batch B] [--dt DT] [--repeat R] [--variants ...]
    [--processes K] [--out FILE] [--json]``: the rows and the guard's summary as one JSON object."""
    import argparse
    import json
    import sys

    parser = argparse.ArgumentParser(prog="python -m jilc.bench --real-arm", description=__doc__.splitlines()[0])
    parser.add_argument("--real-arm", action="store_true", required=True)
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS),
                        help="the variants timed after `off` (default: every option alone, then all)")
    parser.add_argument("--processes", type=int, default=1,
                        help="run the bench in this many fresh processes and report each variant's best (default 1: here)")
    parser.add_argument("--out", default=None, help="also write the JSON object to this file (atomically)")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    if args.processes < 1:
        raise SystemExit(f"--processes: must be >= 1, got {args.processes}")
    if args.processes > 1:
        out = _in_processes(["--real-arm", "--batch", str(args.batch), "--dt", repr(args.dt), "--repeat",
                             str(args.repeat), "--variants", *args.variants], args.processes)
        rows = out["real_arm"]
        for k, run in enumerate(out["processes"]):
            print(f"process {k}: all options {run['summary']['ratio']:.2f}x off" if run["summary"]["ratio"]
                  is not None else f"process {k}", file=sys.stderr)
    else:
        import jax

        jax.config.update("jax_enable_x64", True)
        rows = bench_real_arm(args.batch, args.dt, args.repeat, args.variants)
        out = {"real_arm": rows, "summary": summary(rows)}
    for r in rows:
        print(f"real arm B={r['batch']} dt={r['dt']:g} {r['variant']:>12s}: {r['trial_steps_per_s']:.3e} "
              f"trial-steps/s, {r['ratio_off']:.2f}x off, compile {r['compile_s']:.1f} s", file=sys.stderr)
    text = json.dumps(out)
    if args.out:
        from jilc.results.atomic import atomic_write_text

        atomic_write_text(args.out, text + "\n")
    print(text if args.json else json.dumps(out, indent=1))
    return 0


GUARD = 0.7  # the issue's guard: all options on >= 70 % of off's throughput (same run)
LABELS = dict(off="every option off (the paper's arm)", encoder="encoder, σ = 0 (positions only; the update after the trial)",
              noise="encoder, σ = 1e-4 rad", quantisation="encoder, δ = 1e-5 rad",
              torque_limit="torque limit (1, 4, 1) N m", zoh="digital controller, period 2 steps (ZOH)",
              delay="digital controller, period 2 steps, delay 1", all="all of them (noise, δ, limit, ZOH, delay)")


def table(rows: list) -> str:
    """The markdown table of bench rows: variant, trial-steps/s, × off, compile."""
    lines = ["| variant | trial-steps/s | × off | compile [s] |", "|---|---|---|---|"]
    for r in rows:
        mantissa, exponent = f"{r['trial_steps_per_s']:.2e}".split("e")
        lines.append(f"| {LABELS.get(r['variant'], r['variant'])} | {mantissa}e{int(exponent)} | "
                     f"{r['ratio_off']:.2f} | {r['compile_s']:.1f} |")
    return "\n".join(lines)


def page(record: dict) -> dict:
    """What docs/robust.md renders of docs/results/bench_realarm.json (``before``: the
    bench at the commit before the changes, ``after``: at the commit of ``meta``)."""
    before, after = summary(record["before"]["real_arm"]), summary(record["after"]["real_arm"])
    out = dict(meta=record["meta"], before=before, after=after, table=table(record["after"]["real_arm"]),
               guard=GUARD, meets="meets" if after["ratio"] >= GUARD else "does not meet")
    if "hugepages" in record:  # the same bench with glibc's transparent huge pages (docs/performance.md)
        h = record["hugepages"]
        rows = {k: {r["variant"]: r["trial_steps_per_s"] for r in h[k]["real_arm"]} for k in ("without", "with")}
        out["hugepages"] = dict(command=h["command"], variants=list(rows["without"]),
                                speedup={v: rows["with"][v] / rows["without"][v] for v in rows["without"]},
                                table=_hugepage_table(rows))
    return out


def _hugepage_table(rows: dict) -> str:
    """The markdown table of the bench without and with glibc's huge pages."""
    lines = ["| variant | without [trial-steps/s] | with [trial-steps/s] | with / without |", "|---|---|---|---|"]
    for v, a in rows["without"].items():
        b = rows["with"][v]
        lines.append(f"| {LABELS.get(v, v)} | {a:.3g} | {b:.3g} | {b / a:.2f} |")
    return "\n".join(lines)
