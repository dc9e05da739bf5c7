"""``import jilc`` changes no global state of the user's process (no XLA_FLAGS, no
device count, no x64), and the entry points still compute in float64."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # each test starts fresh Python processes

PROBE = ("import os, jax; {imp}print(os.environ.get('XLA_FLAGS'), jax.config.jax_enable_x64, "
         "jax.config.jax_num_cpu_devices, len(jax.devices()))")


def _probe(imp: str, env=None) -> str:
    env = dict(os.environ if env is None else env)
    env.pop("XLA_FLAGS", None)
    env.pop("JILC_HOST_DEVICES", None)
    out = subprocess.run([sys.executable, "-c", PROBE.format(imp=imp)], capture_output=True, text=True,
                         env=env, timeout=120, check=True)
    return out.stdout.strip()


def test_import_jilc_leaves_xla_flags_devices_and_x64_alone():
    without = _probe("")
    assert without.split()[:2] == ["None", "False"]  # the control: JAX's own defaults
    assert _probe("import jilc; ") == without


def test_entry_points_compute_float64_without_global_x64():
    """run_ilc and contraction_factor scope x64 themselves: their numbers are those of a
    process with x64 on globally, bit for bit (float32 would differ in the 8th digit)."""
    code = ("import jax, jilc; {x64}r = jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), "
            "jilc.paper_gains('set1'), 'bea', dt=0.05, max_iterations=2); "
            "rho = jilc.contraction_factor(jilc.paper_robot(), jilc.paper_estimate(), grid=5, refine=2, steps=5); "
            "print(repr(r.max_abs_error.tolist()), repr(r.u[0, 10].tolist()), repr(rho), jax.config.jax_enable_x64)")
    run = lambda x64: subprocess.run([sys.executable, "-c", code.format(x64=x64)], capture_output=True,
                                     text=True, timeout=300, check=True).stdout.split()
    scoped, global_x64 = run(""), run("jax.config.update('jax_enable_x64', True); ")
    assert scoped[-1] == "False" and global_x64[-1] == "True"
    assert scoped[:-1] == global_x64[:-1]


def test_use_host_devices_splits_the_cpu_and_refuses_after_the_backend_started():
    code = ("import jax, jilc; print(jilc.use_host_devices(3)); print(len(jax.devices()));\n"
            "try:\n    jilc.use_host_devices(2)\nexcept RuntimeError as e:\n    print('refused:', e)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         check=True).stdout.splitlines()
    assert out[:2] == ["3", "3"]
    assert out[2].startswith("refused: host devices: JAX's CPU backend already started with 3 device(s)")


def test_the_session_shares_one_compilation_cache_with_its_subprocesses():
    """README, Development: conftest's persistent compilation cache is this process's
    and, through the environment, the CLI subprocesses' (one directory per session)."""
    import jax

    path = os.environ["JAX_COMPILATION_CACHE_DIR"]
    assert jax.config.jax_compilation_cache_dir == path and os.path.isdir(path)
    out = subprocess.run([sys.executable, "-c", "import jax; print(jax.config.jax_compilation_cache_dir)"],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == path
