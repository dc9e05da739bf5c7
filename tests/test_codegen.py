"""The machine code XLA makes of the trial (README, "Where the time goes"): the
instruction mix of the loops of the compiled kernels, read from the object files that
``--xla_dump_to`` writes, disassembled by binutils' objdump."""

import collections
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from jilc.bench.kernel_profile import loops as _loops  # objdump's loops: target of a backward jump to the jump

pytestmark = [pytest.mark.perf, pytest.mark.slow, pytest.mark.needs("objdump")]

# Compiles the paper arm's iteration of B runs on `devices` devices, its kernels dumped.
COMPILE = """
import sys, numpy as np, jax, jilc
jilc.use_host_devices(2)
jax.config.update("jax_enable_x64", True)
from tests.test_hlo import _iteration_text
_iteration_text(int(sys.argv[1]), devices=int(sys.argv[2]))
"""


def _kernels(tmp_path: Path, B: int, devices: int) -> dict:
    """{kernel name: object file} of the compiled iteration."""
    dump = tmp_path / f"dump{B}"
    # compiled here, not loaded from the suite's persistent cache (which dumps nothing)
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(XLA_FLAGS=f"--xla_dump_to={dump} --xla_dump_hlo_module_re=.*_iteration.*",
               JAX_ENABLE_COMPILATION_CACHE="false")
    root = Path(__file__).resolve().parent.parent
    subprocess.run([sys.executable, "-c", COMPILE, str(B), str(devices)], env=env, cwd=root, check=True,
                   capture_output=True, timeout=600)
    files = list(dump.glob("*.obj-file.*_module.o"))
    assert files, f"no object files dumped in {dump}"
    return {re.sub(r"_kernel_module\.o$|_computation_kernel_module\.o$", "", f.name.split("obj-file.")[1]): f
            for f in files}


def mix(loop: list) -> collections.Counter:
    """Instruction classes of a loop: float64 arithmetic by register width (fma-ymm:
    a packed 4-wide FMA; *-sd: scalar) and the rest."""
    c = collections.Counter(total=len(loop))
    for mnemonic, operands in loop:
        if re.fullmatch(r"vf(n?m(add|sub)\d+)(pd|sd)", mnemonic):
            kind = "fma"
        elif re.fullmatch(r"v(mul|add|sub|div|sqrt)(pd|sd)", mnemonic):
            kind = "arith"
        else:
            c["other"] += 1
            continue
        width = "sd" if mnemonic.endswith("sd") else ("ymm" if "ymm" in operands else "xmm")
        c[f"{kind}-{width}"] += 1
    return c


def test_the_stage_kernels_of_a_large_batch_are_vector_code_of_which_half_is_arithmetic(tmp_path):
    """Batch 1024 (2 devices): 4 kernels (the RK4 stages) have a loop of at least 50
    FMA on ymm registers (4 runs per instruction), and all their arithmetic is there
    (the time-only signals' kernel is scalar, one time per sample); in each, float arithmetic
    is 45-65 % of the loop's 240-330 instructions, the rest loads and stores of its
    inputs, outputs and spilled values, and the loop's own control."""
    stages = {}
    for name, obj in _kernels(tmp_path, 1024, 2).items():
        for loop in _loops(obj):
            c = mix(loop)
            if c["fma-ymm"] >= 50:
                stages[name] = c
    assert len(stages) == 4, stages
    for name, c in stages.items():
        arithmetic = c["fma-ymm"] + c["arith-ymm"]
        assert c["fma-sd"] + c["arith-sd"] + c["fma-xmm"] + c["arith-xmm"] == 0, (name, c)
        assert 240 <= c["total"] <= 330, (name, c)
        assert 0.45 <= arithmetic / c["total"] <= 0.65, (name, c)


def test_a_small_batchs_one_kernel_trial_loop_is_scalar_code(tmp_path):
    """3 runs on one device, the trial loop compiled into one kernel (engine/runtime.py):
    its arithmetic is scalar (vmulsd, vfmadd...sd), one run at a time, with a
    small fraction on vector registers."""
    kernels = _kernels(tmp_path, 3, 1)
    counts = collections.Counter()
    for name, obj in kernels.items():
        if "call" in name:
            for loop in _loops(obj):
                counts += mix(loop)
    scalar = counts["fma-sd"] + counts["arith-sd"]
    vector = counts["fma-ymm"] + counts["arith-ymm"] + counts["fma-xmm"] + counts["arith-xmm"]
    assert scalar >= 500 and vector <= 0.25 * scalar, counts


@pytest.mark.needs("llvm-mca")
def test_llvm_mca_puts_the_stage_kernels_near_130_cycles_an_iteration_bound_by_the_fma_pipes(tmp_path):
    """README, "Where the time goes": llvm-mca's steady state of each RK4 stage kernel's
    loop (4 runs an iteration) is 110-150 cycles; on Zen 3 (the README's EPYC) the two
    resources with the most pressure are FP pipes 0 and 1, where FMA and multiplies run."""
    from jilc.bench.kernel_profile import static_cycles

    host = subprocess.run(["llvm-mca", "--version"], capture_output=True, text=True).stdout
    found = 0
    for name, obj in _kernels(tmp_path, 1024, 2).items():
        for loop in _loops(obj):
            if mix(loop)["fma-ymm"] >= 50:
                r = static_cycles(loop)
                assert 110 <= r["cycles"] <= 150, (name, r)
                if "znver3" in host:
                    assert {res for res, _ in r["bound"][:2]} == {"Zn3FPP0", "Zn3FPP1"}, (name, r)
                found += 1
    assert found == 4


DRAWS = """
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from jilc.engine.components import randomness
jax.jit(randomness.sample_normals, static_argnums=(1, 2, 3)).lower(
    jnp.zeros((1024, 2), jnp.uint32), 256, 3, jnp.float64).compile()
"""


def test_the_encoders_draws_are_vector_code_that_calls_no_function(tmp_path):
    """components/randomness.py (docs/robust.md#throughput): a chunk's normals are one
    kernel whose loops hold their logarithm, square root, cosine and sine inline on ymm
    registers; XLA's float64 log would be a libm call per element (4 an iteration)."""
    dump = tmp_path / "draws"
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(XLA_FLAGS=f"--xla_dump_to={dump}", JAX_ENABLE_COMPILATION_CACHE="false")
    subprocess.run([sys.executable, "-c", DRAWS], env=env, cwd=Path(__file__).resolve().parent.parent, check=True,
                   capture_output=True, timeout=600)
    found = [loop for f in dump.glob("*.obj-file.*_module.o") for loop in _loops(f) if len(loop) > 30]
    assert found
    assert all(not m.startswith("call") for loop in found for m, _ in loop)
    assert max(mix(loop)["fma-ymm"] + mix(loop)["arith-ymm"] for loop in found) >= 40
