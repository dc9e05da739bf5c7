"""The one-kernel loop bound (engine/runtime.py): how it enters XLA_FLAGS, and which
trial loops XLA then compiles into one kernel (README, "Where the time goes")."""

import os
import subprocess
import sys

import pytest

from jilc.engine.runtime import HOIST_OPTION, small_loop_bytes, with_small_loop_bytes
from jilc.engine.thresholds import HOIST_BYTES, HOIST_RUNS


def test_the_bound_joins_other_flags_and_leaves_the_callers_extra_options_alone():
    assert with_small_loop_bytes("") == f"--xla_backend_extra_options={HOIST_OPTION}=24576"
    assert with_small_loop_bytes(" --xla_cpu_enable_fast_math=false ", 100) == (
        f"--xla_cpu_enable_fast_math=false --xla_backend_extra_options={HOIST_OPTION}=100")
    theirs = "--xla_backend_extra_options=xla_cpu_disable_loop_unrolling"
    assert with_small_loop_bytes(theirs) == theirs
    assert small_loop_bytes(with_small_loop_bytes("", 4096)) == 4096
    assert small_loop_bytes(theirs) is None and small_loop_bytes("") is None


@pytest.mark.parametrize("bad", [-1, 1.5, True, "24576"])
def test_a_bad_bound_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"^loop_bytes: must be an integer >= 0, got "):
        with_small_loop_bytes("", bad)


def test_use_host_devices_set_the_bound_of_this_session():
    # conftest calls jilc.use_host_devices(2), as the CLI, the bench and the notebook do
    assert HOIST_BYTES == 24 * 1024 and small_loop_bytes() == HOIST_BYTES


@pytest.mark.slow
def test_import_sets_no_bound_and_use_host_devices_sets_it_before_the_backend_starts():
    code = ("import os, jilc; before = os.environ.get('XLA_FLAGS'); jilc.use_host_devices(1); "
            "from jilc.engine.runtime import small_loop_bytes; print(before, small_loop_bytes())")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None", str(HOIST_BYTES)]
    code = "import jilc; jilc.use_host_devices(1, loop_bytes=None); import os; print(os.environ.get('XLA_FLAGS'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None"]


def _hoisted_loops(text: str) -> int:
    """Loops XLA compiled into one kernel: calls that SmallWhileLoopHoistingPass made."""
    return sum(1 for line in text.splitlines() if " call(" in line and "xla_cpu_small_call" in line)


@pytest.mark.perf
@pytest.mark.slow
def test_batches_up_to_hoist_runs_per_device_run_their_trial_as_one_kernel():
    from tests.test_hlo import _iteration_text, pipelined_program_text

    assert HOIST_RUNS == 8
    assert _hoisted_loops(_iteration_text(1)) >= 1
    assert _hoisted_loops(_iteration_text(HOIST_RUNS, devices=1)) >= 1
    assert _hoisted_loops(_iteration_text(HOIST_RUNS + 2, devices=1)) == 0
    assert _hoisted_loops(_iteration_text(2 * HOIST_RUNS, devices=2)) >= 1  # 8 runs per device
    assert _hoisted_loops(_iteration_text(64)) == 0
    assert _hoisted_loops(pipelined_program_text(1, 32)) == 0  # 32 trials per call keep their kernels
