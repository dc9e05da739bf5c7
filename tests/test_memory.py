"""Memory (jilc.engine.memory): the estimate that refuses a batch too large for the
host, the plan that splits a batch into sub-batches (checked without running
anything), the README's memory figures, the budget from the environment, and the
compiled iteration's own memory (XLA's accounting), which substeps do not grow."""

import math

import jax.numpy as jnp
import pytest

from jilc.engine import memory
from jilc.engine.batch import prepare
from jilc.engine.iteration import batched_iteration as _iteration
from jilc.engine.memory import Available, check_memory, device_bytes, host_bytes, plan_batch
from tests.test_ilc import DT, ESTIMATE, ROBOT, SET1

GiB = 2**30


@pytest.mark.slow
def test_substeps_cost_no_memory():
    """The feed-forward lives on the sample grid: 100 substeps per sample need the
    device memory of one (XLA's own accounting of the compiled iteration)."""
    sizes = {}
    for substeps in (1, 100):
        batch = prepare(ROBOT, ESTIMATE, SET1, ["bea", "co"], dt=DT, substeps=substeps)
        u = tuple(jnp.zeros((batch.st.samples, 2)) for _ in range(3))
        m = _iteration.lower(batch.st, batch.p, u, jnp.ones(2, bool), False).compile().memory_analysis()
        sizes[substeps] = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
    assert sizes[100] <= 1.05 * sizes[1], sizes


def test_memory_estimate_refuses_a_batch_that_cannot_fit():
    with pytest.raises(ValueError, match=r"batch: .* GiB of memory, .* GiB are available"):
        check_memory(B=10**6, N=628318, n=3, K=100)
    check_memory(B=6, N=6283, n=3, K=100)  # the paper table fits


def test_the_plan_splits_into_equal_sub_batches_that_are_multiples_of_the_devices():
    N, n, K, grid = 6283, 3, 100, device_bytes(1, 6283, 3)
    host = host_bytes(100, N, n, K)
    assert plan_batch(100, N, n, K, have=Available(shared=host + 100 * grid)) == (100, 1)
    assert plan_batch(100, N, n, K, have=Available(shared=host + 99 * grid)) == (50, 2)  # not 99 + 1
    assert plan_batch(100, N, n, K, have=Available(shared=host + 40 * grid)) == (34, 3)
    assert plan_batch(100, N, n, K, devices=4, have=Available(shared=host + 40 * grid)) == (36, 3)
    # an accelerator: each device's memory bounds the device part, the host's the results
    gpu = Available(host=host, device=10 * grid)
    assert plan_batch(100, N, n, K, devices=2, have=gpu) == (20, 5)
    with pytest.raises(ValueError, match=r"GiB are available on the host"):
        plan_batch(100, N, n, K, devices=2, have=Available(host=host - 1, device=10 * grid))
    with pytest.raises(ValueError, match=r"GiB are available per device"):
        plan_batch(100, N, n, K, have=Available(host=host, device=grid - 1))
    # the results alone do not fit: refused, whatever the split
    with pytest.raises(ValueError, match=r"^batch: 100 runs x 6284 samples need about .* GiB of memory, "
                                         r".* GiB are available \(the results on the host alone"):
        plan_batch(100, N, n, K, have=Available(shared=host))


def test_the_readme_memory_figures():
    """README, "Batches larger than memory": one (N+1, B, n) grid of 1024 runs at dt =
    1e-5 is 15.4 GB; one call needs four of them (61.8 GB), a split run two on the host (three
    with checkpoints) and two per sub-batch on the devices."""
    N = round(2 * math.pi / 1e-5)
    grid = device_bytes(1024, N, 3) / 2
    assert round(grid / 1e9, 1) == 15.4
    assert round(memory.memory_estimate(1024, N, 3, 100) / 1e9, 1) == 61.8
    assert round(host_bytes(1024, N, 3, 100, checkpoint=True) / 1e9, 1) == 46.3
    with pytest.raises(ValueError, match="on the host"):  # a 24 GiB host cannot hold their results
        plan_batch(1024, N, 3, 100, have=Available(host=24 * GiB, device=80 * GiB))
    assert plan_batch(512, N, 3, 100, have=Available(shared=20 * GiB)) == (171, 3)  # 15.4 GB of results, 30 MB per run


def test_every_trial_records_its_positions_up_to_the_readme_batch_sizes():
    """README, "Memory": one grid of positions of at most 128 MiB is recorded in every
    trial: up to 8,890 runs at dt = 1e-2, 889 at 1e-3, 8 at 1e-5 (a device holds three
    grids then, else two)."""
    assert memory.RECORD_GRID_BYTES == 128 * 2 ** 20
    for dt, most in ((1e-2, 8890), (1e-3, 889), (1e-5, 8)):
        N = round(2 * math.pi / dt)
        assert memory.records_every_trial(most, N, 3) and not memory.records_every_trial(most + 1, N, 3)
        assert device_bytes(most, N, 3) == 3 * 8 * (N + 1) * most * 3
        assert device_bytes(most + 1, N, 3) == 2 * 8 * (N + 1) * (most + 1) * 3
    assert memory.records_every_trial(10 ** 6, 628, 3, M=10)  # saved trajectories: always


def test_budget_from_the_environment_and_byte_counts(monkeypatch):
    assert memory.parse_bytes("4G") == 4 * GiB and memory.parse_bytes(1000) == 1000
    assert memory.parse_bytes("1.5GiB") == int(1.5 * GiB)
    with pytest.raises(ValueError, match=r"^memory_budget: must be a number of bytes"):
        memory.parse_bytes("lots")
    monkeypatch.setenv(memory.BUDGET_ENV, "3M")
    assert memory.available() == Available(shared=3 * 2**20, forced=True)  # this CPU backend: one memory
    assert memory.available("5M").shared == 5 * 2**20  # the argument wins
    monkeypatch.setenv(memory.BUDGET_ENV, "x")
    with pytest.raises(ValueError, match=rf"^{memory.BUDGET_ENV}: "):
        memory.available()
