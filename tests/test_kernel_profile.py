"""``python -m jilc.bench.kernel_profile`` (README, "Where the time goes"): its parsers on
hand-checkable input, llvm-mca on loops whose cycles follow from the CPU's pipes, and
one profile of a small batch."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jilc.bench import kernel_profile as kp

pytestmark = pytest.mark.perf
needs_mca = pytest.mark.needs("llvm-mca")
needs_objdump = pytest.mark.needs("objdump")


def _loop(lines):
    body = [tuple((line.split(None, 1) + [""])[:2]) for line in lines]
    return body + [("jne", "0 <loop>")]


def test_lanes_and_packed_fma_by_hand():
    assert kp.lanes(_loop(["vmulsd %xmm1, %xmm2, %xmm3"])) == 1
    assert kp.lanes(_loop(["vaddpd %xmm1, %xmm2, %xmm3"])) == 2
    assert kp.lanes(_loop(["vaddpd %ymm1, %ymm2, %ymm3", "vmulsd %xmm1, %xmm2, %xmm3"])) == 4
    assert kp.lanes(_loop(["vfmadd231ps %ymm1, %ymm2, %ymm3"])) == 8
    assert kp.lanes(_loop(["vmovupd (%rax), %ymm0"])) == 1  # a move is no arithmetic
    fma = _loop(["vfmadd213pd %ymm1, %ymm2, %ymm3", "vfnmadd231pd %ymm1, %ymm2, %ymm3",
                 "vfmadd231sd %xmm1, %xmm2, %xmm3", "vfmadd231pd %xmm1, %xmm2, %xmm3"])
    assert kp.packed_fma(fma) == 2


def test_kernel_objects_names_them_as_the_profiler_does(tmp_path):
    for f in ("module_0008.jit__iteration.obj-file.pad_reduce_fusion.4_kernel_module.o",
              "module_0008.jit__iteration.obj-file.__compute_module_wrapped_add.1.o",
              "module_0008.jit__iteration.cpu_after_optimizations.txt"):
        (tmp_path / f).write_bytes(b"")
    assert sorted(kp.kernel_objects(tmp_path)) == ["pad_reduce_fusion.4", "wrapped_add.1"]


def test_hlo_opcodes_of_a_module_text():
    text = """HloModule m
%fused (p: f64[4]) -> f64[4] {
  %p = f64[4]{0} parameter(0)
  ROOT %m = f64[4]{0} multiply(%p, %p)
}
ENTRY %main (a: f64[4]) -> (f64[4], s32[]) {
  %a = f64[4]{0} parameter(0)
  %fusion.3 = f64[4]{0} fusion(%a), kind=kLoop, calls=%fused
  %w = (f64[4]{0}, s32[]) while(%t), condition=%c, body=%b
  ROOT %copy.6 = (f64[4]{0}, s32[]) tuple(%fusion.3, %x)
}"""
    ops = kp.hlo_opcodes(text)
    assert ops["fusion.3"] == "fusion" and ops["w"] == "while" and ops["copy.6"] == "tuple"
    assert ops["m"] == "multiply" and ops["p"] == "parameter"


@needs_mca
def test_llvm_mca_cycles_of_loops_whose_bound_is_known():
    """8 independent packed adds: two add pipes on Zen 3 (FP2, FP3) and on Intel since
    Skylake (ports 0, 1), so 4 cycles an iteration. A chain of 4 dependent adds: 4 times
    the add's latency (3 cycles on Zen 3, 4 on Skylake)."""
    independent = _loop([f"vaddpd %ymm8, %ymm{i}, %ymm{i}" for i in range(8)])
    r = kp.static_cycles(independent)
    assert 3.5 <= r["cycles"] <= 4.6, r
    assert r["bound"] and all(0 <= p <= 100 for _, p in r["bound"]), r
    chain = _loop(["vaddpd %ymm8, %ymm0, %ymm0"] * 4)
    assert 11.5 <= kp.static_cycles(chain)["cycles"] <= 16.5


def test_the_clock_is_measured_or_none():
    ghz = kp.clock_ghz(2_000_000)
    try:
        import numba  # noqa: F401
    except ImportError:
        assert ghz is None
    else:
        assert 0.5 < ghz < 7.0, ghz


@pytest.mark.slow
@needs_objdump
def test_a_profile_of_a_small_batch():
    """64 runs pinned to one core: no fusion split over threads, the four RK4 stage
    kernels are the ones with a loop of >= 50 packed FMA, and the kernels' times add up
    to no more than the traced call (one core: they run one after another)."""
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-m", "jilc.bench.kernel_profile", "--batch", "64", "--dt", "1e-2",
                          "--repeat", "1", "--json"], cwd=root, capture_output=True, text=True, timeout=600,
                         check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    assert r["pinned"] and r["partitions"] == 0 and r["padded"] == 64 and r["samples"] == 629 <= r["steps"]
    stages = [k for k in r["kernels"] if k.get("packed_fma", 0) >= 50]
    assert len(stages) == 4, [k["kernel"] for k in r["kernels"]]
    assert all(k["lanes"] == 4 and k["calls"] == r["steps"] for k in stages)
    assert 0.3 * r["traced_us_per_step"] <= r["kernels_us_per_step"] <= 1.02 * r["traced_us_per_step"]
    if shutil.which("llvm-mca"):
        assert all(60 <= k["mca_cycles"] <= 300 for k in stages), stages
    if r["clock_ghz"] is not None:
        assert all(k["cycles_per_iteration"] > 0 for k in stages)
    assert "untraced" in out and "pad_reduce_fusion" in out  # the table was printed too


@pytest.mark.needs("as", "objdump")
def test_loops_of_an_assembled_object_file(tmp_path):
    """A function with one loop of 3 instructions (the backward jump included) after 2
    that are not in it: loops() finds that loop and only it."""
    src = tmp_path / "f.s"
    src.write_text(""".text
.globl f
f:
    xorl %eax, %eax
    vxorpd %ymm0, %ymm0, %ymm0
.Lloop:
    vaddpd %ymm1, %ymm0, %ymm0
    incl %eax
    jne .Lloop
    ret
""")
    obj = tmp_path / "f.o"
    subprocess.run(["as", "-o", str(obj), str(src)], check=True)
    found = kp.loops(obj)
    assert [[m for m, _ in loop] for loop in found] == [["vaddpd", "inc", "jne"]], found
    assert found[0][0][1] == "%ymm1,%ymm0,%ymm0"
