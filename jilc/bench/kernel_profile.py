"""``python -m jilc.bench.kernel_profile``: one sample of the batched iteration, kernel by kernel.

What the bench's throughput rows cannot say: where a sample's time goes and what
bounds each part. This compiles the bench's batch (the paper arm, BEA and CO of the
three gain sets, no trial cut) as one ILC iteration, times it untraced, traces one
call with ``jax.profiler`` and reports for every compiled kernel its calls and time
per step of the trial's scan (one sample; the scan runs the grid rounded up to whole
chunks, its last steps masked). XLA writes the kernels' object files
(``--xla_dump_to``); with binutils' ``objdump`` and LLVM's ``llvm-mca`` on PATH each
kernel's longest loop is handed to
llvm-mca, which computes the loop's steady-state cycles per iteration on this CPU
(``-mcpu=native``) from its scheduling model, and the resources that bound it. With
Numba installed (the ``[bench]`` extra) the process also measures its core's clock
(:func:`clock_ghz`), so that a kernel's measured time per iteration reads in cycles
beside llvm-mca's.

By default the process is pinned to one core before JAX starts (``--cpu``): XLA then
splits no kernel over threads (it partitions a fusion over the CPUs the process may
use), every kernel runs on that core one after the other, and a kernel's time is one
core's. ``--cpu -1`` leaves the process on every core.

    python -m jilc.bench.kernel_profile --batch 1024
    python -m jilc.bench.kernel_profile --batch 1024 --json
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["clock_ghz", "kernel_objects", "loops", "lanes", "packed_fma", "static_cycles", "hlo_opcodes",
           "hlo_steps", "step_times", "trace_durations", "profile", "main"]

MCA_ITERATIONS = 200  # llvm-mca simulates this many iterations of a loop


def clock_ghz(n: int = 50_000_000) -> float | None:
    """This core's clock in GHz, from a chain of n dependent multiply-adds (a multiply
    and an add, 3 + 3 cycles of latency on AMD Zen 2 to 4: 6 cycles a link; on Intel
    since Skylake they take 4 + 4, and the figure reads 4/3 too high), best of 3; None
    without Numba."""
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(fastmath=False)  # no contraction: a vmulsd then a vaddsd per link
    def chain(n, a, b):
        x = 1.0
        for _ in range(n):
            x = x * a + b
        return x

    chain(10, 0.5, 0.5)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        chain(n, 0.999999, 1e-6)
        best = min(best, time.perf_counter() - t0)
    return 6 * n / best / 1e9


def kernel_objects(dump: Path) -> dict:
    """{kernel name, as the profiler names it: object file} of the dumped iteration."""
    out = {}
    for f in dump.glob("*.obj-file.*.o"):
        name = f.name.split("obj-file.", 1)[1]
        name = re.sub(r"_kernel_module\.o$", "", name)
        name = re.sub(r"^__compute_module_(.*)\.o$", r"\1", name)
        out[name] = f
    return out


def loops(obj: Path) -> list:
    """The instructions (mnemonic, operands) of each loop of an object file (AT&T
    syntax): from the target of every backward jump to the jump."""
    text = subprocess.run(["objdump", "-d", "--no-show-raw-insn", "-M", "att", str(obj)], capture_output=True,
                          text=True, check=True).stdout
    code = [(int(m.group(1), 16), m.group(2), m.group(3).strip()) for m in
            (re.match(r"\s*([0-9a-f]+):\s+(\S+)\s*(.*)", line) for line in text.splitlines()) if m]
    at = {a: i for i, (a, _, _) in enumerate(code)}
    found = []
    for i, (a, mnemonic, operands) in enumerate(code):
        target = re.match(r"([0-9a-f]+) <", operands)
        if mnemonic.startswith("j") and target and int(target.group(1), 16) < a:
            start = at.get(int(target.group(1), 16))
            if start is not None:
                found.append([(m, ops) for _, m, ops in code[start:i + 1]])
    return found


def lanes(loop: list) -> int:
    """Array elements one iteration of ``loop`` computes: the lanes of its widest
    packed float arithmetic (ymm: 32 bytes, xmm: 16, of doubles or singles), 1 if it
    has none."""
    best = 1
    for mnemonic, operands in loop:
        m = re.fullmatch(r"v(?:f(?:n?m(?:add|sub)\d+)|mul|add|sub|div|sqrt|max|min)(p[sd])", mnemonic)
        if m:
            width = 32 if "%ymm" in operands else 16
            best = max(best, width // (8 if m.group(1) == "pd" else 4))
    return best


def packed_fma(loop: list) -> int:
    """The loop's FMA instructions on ymm registers (4 doubles or 8 singles each)."""
    return sum(1 for m, ops in loop if re.fullmatch(r"vf(n?m(add|sub)\d+)(pd|ps)", m) and "%ymm" in ops)


def static_cycles(loop: list) -> dict | None:
    """llvm-mca's steady state of ``loop`` on this CPU: ``cycles`` per iteration and
    the resources with the most pressure (``bound``: [(resource, % of cycles)]); None
    without llvm-mca."""
    if shutil.which("llvm-mca") is None:
        return None
    body = "\n".join(f"{m} {ops}".split("#")[0].split("<")[0].strip() for m, ops in loop[:-1])
    run = subprocess.run(["llvm-mca", "-mcpu=native", f"-iterations={MCA_ITERATIONS}", "-bottleneck-analysis"],
                         input=body + "\n", capture_output=True, text=True)
    total = re.search(r"Total Cycles:\s+(\d+)", run.stdout)
    if run.returncode or total is None:
        raise RuntimeError(f"llvm-mca failed: {run.stderr.strip().splitlines()[:1]}")
    bound = re.findall(r"^\s+-\s+(\S+)\s+\[\s*([\d.]+)%\s*\]", run.stdout, re.M)
    return dict(cycles=int(total.group(1)) / MCA_ITERATIONS,
                bound=sorted(((r, float(p)) for r, p in bound), key=lambda x: -x[1])[:3])


CONTAINERS = ("while", "conditional", "call")  # HLO ops whose trace events hold their kernels' time


def hlo_opcodes(text: str) -> dict:
    """{instruction name: opcode} of an optimized HLO module's text."""
    return dict(re.findall(r"^\s*(?:ROOT )?%([\w.\-]+) = .*? ([a-z][\w\-]*)\(", text, re.M))


def hlo_steps(text: str, steps) -> dict:
    """{instruction name: the named step of the trial it belongs to} of an optimized HLO
    module's text, from each instruction's ``op_name`` metadata (the ``jax.named_scope``
    of :data:`jilc.engine.trial.SAMPLE_STEPS`); "other" where no step is named."""
    out = {}
    for name, op_name in re.findall(r'^\s*(?:ROOT )?%([\w.\-]+) = .*?op_name="([^"]*)"', text, re.M):
        parts = op_name.split("/")
        out[name] = next((s for s in steps if s in parts), "other")
    return out


def step_times(rows: list) -> dict:
    """{named step: us per scan step} summed over the kernel rows (their ``step``)."""
    out = collections.Counter()
    for r in rows:
        out[r.get("step", "other")] += r["us_per_step"]
    return dict(out)


def trace_durations(trace_dir: Path) -> dict:
    """{event name: (calls, total microseconds)} of the complete events of the
    perfetto trace that ``jax.profiler.trace(create_perfetto_trace=True)`` wrote."""
    files = sorted(trace_dir.glob("**/*.trace.json.gz"))
    if not files:
        raise RuntimeError(f"kernel_profile: no perfetto trace written in {trace_dir}")
    events = json.load(gzip.open(files[-1]))
    events = events["traceEvents"] if isinstance(events, dict) else events
    calls, total = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X":
            calls[e["name"]] += 1
            total[e["name"]] += e["dur"]
    return {name: (calls[name], total[name]) for name in calls}


def _program(B: int, dt: float, devices: int, dtype: str, alias_pad: bool):
    """The bench's batch compiled as one iteration: (compiled, fresh, run, place, st),
    where fresh() makes u_0 = 0 on the devices and run(u) calls the iteration on it and
    waits: (seconds, outputs)."""
    import jax
    import numpy as np

    from jilc.bench.throughput import uncut_batch
    from jilc.engine import planner
    from jilc.engine.iteration import batched_iteration
    from jilc.engine.parallel import DeviceLayout

    batch = uncut_batch(B, dt, dtype=dtype)
    st = batch.st
    itemsize = np.dtype(dtype).itemsize if alias_pad else None
    place = DeviceLayout(B, planner.shards(B, devices, planner.Machine.current()), itemsize=itemsize)
    p = place.put_tree(batch.p)
    active = place.put(np.ones((B,), bool), fill=False)

    def fresh():
        return jax.block_until_ready(tuple(place.zeros((st.samples, B), dtype) for _ in range(st.n)))

    compiled = batched_iteration.lower(st, p, fresh(), active, False, mesh=place.mesh).compile()

    def run(u):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(p, u, active, False))
        return time.perf_counter() - t0, out

    return compiled, fresh, run, place, st


def _kernel_rows(events: dict, objects: dict, ops: dict, steps: int, ghz, per_device: int) -> list:
    """One row per HLO instruction that the trace timed (containers apart), with its
    loop's static cycles; ``ghz`` None: no measured cycles (no clock, or kernels split
    over threads)."""
    rows = []
    for name, (n_calls, total_us) in events.items():
        if ops.get(name) in (None,) + CONTAINERS:
            continue  # not an HLO instruction, or one whose time is its kernels'
        row = dict(kernel=name, opcode=ops[name], calls=n_calls, us_per_step=total_us / steps,
                   us_per_call=total_us / n_calls)
        found = loops(objects[name]) if name in objects else []
        if found:
            loop = max(found, key=len)
            row.update(loop_instructions=len(loop), lanes=lanes(loop), packed_fma=packed_fma(loop))
            mca = static_cycles(loop)
            if mca is not None:
                row.update(mca_cycles=mca["cycles"], mca_bound=mca["bound"])
            if ghz is not None and row["lanes"] > 1:
                # one core; a vector loop over the device's runs, `lanes` runs an iteration
                iterations = math.ceil(per_device / row["lanes"])
                row["cycles_per_iteration"] = row["us_per_call"] * 1e3 * ghz / iterations
        rows.append(row)
    return sorted(rows, key=lambda r: -r["us_per_step"])


def profile(B: int, dt: float, devices: int, dtype: str, repeat: int, dump: Path, work: Path,
            pinned: bool, alias_pad: bool = True) -> dict:
    """The report of one batch (see the module doc); XLA must dump to ``dump``."""
    import jax
    import numpy as np

    compiled, fresh, run, place, st = _program(B, dt, devices, dtype, alias_pad)
    _, out = run(fresh())  # warm-up
    if int(np.sum(place.take(out[1].j_star) != st.N + 1)):
        raise RuntimeError("kernel_profile: a trial was cut; its samples would not all be computed")
    del out
    best = min(run(fresh())[0] for _ in range(repeat))
    u = fresh()  # made before the trace, which then holds the iteration's kernels only
    with jax.profiler.trace(str(work), create_perfetto_trace=True):
        traced = run(u)[0]
    text = compiled.as_text()
    partitions = text.count("outer_dimension_partitions")
    ghz = clock_ghz()
    rows = _kernel_rows(trace_durations(work), kernel_objects(dump), hlo_opcodes(text), st.samples,
                        ghz if pinned and partitions == 0 else None, place.padded // place.devices)
    from jilc.engine.trial import SAMPLE_STEPS

    named = hlo_steps(text, SAMPLE_STEPS)
    for r in rows:
        r["step"] = named.get(r["kernel"], "other")
    return dict(batch=B, padded=place.padded, dt=dt, samples=st.N + 1, steps=st.samples, devices=place.devices,
                dtype=dtype, pinned=pinned, partitions=partitions, clock_ghz=ghz,
                untraced_us_per_step=best * 1e6 / st.samples, traced_us_per_step=traced * 1e6 / st.samples,
                trial_steps_per_s=B * (st.N + 1) / best,
                kernels_us_per_step=sum(r["us_per_step"] for r in rows), steps_us=step_times(rows), kernels=rows)


def _print(report: dict) -> None:
    ghz = report["clock_ghz"]
    print(f"batch {report['batch']} (padded to {report['padded']}), dt {report['dt']:g} "
          f"({report['samples']} samples, {report['steps']} steps of the scan), {report['dtype']}, "
          f"{report['devices']} device(s), {'pinned to one core' if report['pinned'] else 'every core'}, "
          f"fusions split over threads: {report['partitions']}, clock "
          f"{'%.2f GHz' % ghz if ghz else 'not measured (no Numba)'}")
    print(f"untraced {report['untraced_us_per_step']:.1f} us per step ({report['trial_steps_per_s']:.3g} "
          f"trial-steps/s); traced {report['traced_us_per_step']:.1f}, of which kernels "
          f"{report['kernels_us_per_step']:.1f}")
    print("per named step of the sample (us per scan step): " + ", ".join(
        f"{k} {v:.1f}" for k, v in sorted(report["steps_us"].items(), key=lambda kv: -kv[1])))
    print(f"{'kernel':44s} {'calls':>7s} {'us/step':>9s} {'us/call':>8s} {'insns':>5s} {'lanes':>5s} "
          f"{'fma':>4s} {'cyc/it':>7s} {'mca':>7s}  bound")
    for r in report["kernels"]:
        if r["us_per_step"] < 0.05:
            continue
        f = lambda k, fmt: (fmt % r[k]) if r.get(k) is not None else "-"  # noqa: E731
        bound = ", ".join(f"{n} {p:.0f}%" for n, p in r.get("mca_bound", []))
        print(f"{r['kernel'][:44]:44s} {r['calls']:7d} {r['us_per_step']:9.2f} {r['us_per_call']:8.2f} "
              f"{f('loop_instructions', '%d'):>5s} {f('lanes', '%d'):>5s} {f('packed_fma', '%d'):>4s} "
              f"{f('cycles_per_iteration', '%.1f'):>7s} {f('mca_cycles', '%.1f'):>7s}  {bound}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jilc.bench.kernel_profile", description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--devices", type=int, default=1)
    ap.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cpu", type=int, default=None,
                    help="the core to pin the process to before JAX starts (default: the first it may use; "
                         "-1: every core)")
    ap.add_argument("--no-alias-pad", action="store_true",
                    help="no padding of a device's share against 4K aliasing "
                         "(jilc.engine.parallel.device_share)")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    a = ap.parse_args(argv)
    for key in ("batch", "devices", "repeat"):
        if getattr(a, key) < 1:
            ap.error(f"--{key}: must be >= 1, got {getattr(a, key)}")
    if not (a.dt > 0 and math.isfinite(a.dt)):
        ap.error(f"--dt: must be a finite number > 0, got {a.dt}")
    if a.batch % a.devices:
        ap.error(f"--batch: must be a multiple of --devices ({a.devices}), got {a.batch}")
    allowed = sorted(os.sched_getaffinity(0))
    cpu = allowed[0] if a.cpu is None else a.cpu
    pinned = cpu != -1
    if pinned:
        if cpu not in allowed:
            ap.error(f"--cpu: this process may use cores {allowed}, got {cpu}")
        os.sched_setaffinity(0, {cpu})  # threads started from here on inherit it
    with tempfile.TemporaryDirectory(prefix="jilc-kernels-") as tmp:
        dump, work = Path(tmp) / "dump", Path(tmp) / "trace"
        os.environ["XLA_FLAGS"] = " ".join(filter(None, (os.environ.get("XLA_FLAGS", ""),
                                                         f"--xla_dump_to={dump}",
                                                         "--xla_dump_hlo_module_re=.*_iteration.*")))
        import jax

        import jilc

        jilc.use_host_devices(a.devices)
        jax.config.update("jax_enable_x64", True)
        jax.config.update("jax_enable_compilation_cache", False)  # a cached program dumps no kernels
        report = profile(a.batch, a.dt, a.devices, a.dtype, a.repeat, dump, work, pinned, not a.no_alias_pad)
    _print(report)
    if a.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
