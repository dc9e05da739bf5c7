"""The benchmark runs and prints its JSON schema (timings themselves are not asserted)."""

import json
import math
import subprocess
import sys

import pytest

from jilc.bench.throughput import numpy_peer_samples
from jilc.bench.peers import numba_loop

pytestmark = pytest.mark.perf


@pytest.mark.slow
def test_bench_json_schema():
    proc = subprocess.run(
        [sys.executable, "-m", "jilc.bench", "--batch", "2", "--dt", "0.01", "--single-dt", "0",
         "--paper-dt", "0", "--numpy-batch", "2", "--variant-batch", "2", "--repeat", "1", "--iterations", "2",
         "--numpy-peer-samples", "100", "--ur5-batch", "--pipeline", "4", "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(out) >= {"results", "paper_table_s", "peak_rss_mb", "peers"}
    impls = {r["impl"] for r in out["results"]}
    peers = {"numpy-batch"} | ({"numba"} if numba_loop.AVAILABLE else set())
    assert impls == {"jax", "jax-variants", "numpy"} | peers
    for r in out["results"]:
        assert set(r) >= {"impl", "batch", "dt", "substeps", "dtype", "devices", "trial_steps_per_s",
                          "s_per_iteration", "compile_s"}
        assert r["trial_steps_per_s"] > 0 and r["batch"] == 2
        if r["impl"] == "jax":  # --pipeline 4: 4 pipelined trials per call, one call (at dt = 0.01,
            # the 16 of run_ilc's default for 2 runs would learn until the trials are cut)
            assert r["pipeline"] == 4 and r["iterations"] == 4
    rows = {r["impl"]: r for r in out["results"]}
    N = round(2 * math.pi / 0.01)
    # The NumPy peer: timed on the first 100 samples, extrapolated to the N + 1 per trial-step.
    numpy_peer = rows["numpy-batch"]
    assert numpy_peer["samples"] == 100 + 1 and numpy_peer["extrapolated"] is True and numpy_peer["threads"] == 1
    assert math.isclose(numpy_peer["s_per_iteration"], 2 * (N + 1) / numpy_peer["trial_steps_per_s"], rel_tol=1e-9)
    # Each jax row's ratios are its throughput over the peer's of this run.
    jax_row = rows["jax"]
    assert math.isclose(jax_row["ratio_numpy_batch"],
                        jax_row["trial_steps_per_s"] / numpy_peer["trial_steps_per_s"], rel_tol=1e-12)
    assert out["peers"]["numpy_batch"]["numpy"] and "blas_threads" in out["peers"]["numpy_batch"]
    assert out["peers"]["numba"]["available"] is numba_loop.AVAILABLE
    if numba_loop.AVAILABLE:
        numba_row = rows["numba"]
        assert numba_row["samples"] == N + 1 and numba_row["extrapolated"] is False
        assert 1 <= numba_row["threads"] <= out["peers"]["numba"]["threads"]
        assert jax_row["ratio_numba"] > 0
        assert math.isclose(jax_row["ratio_numba"], jax_row["trial_steps_per_s"] / numba_row["trial_steps_per_s"],
                            rel_tol=1e-12)
    else:
        assert jax_row["ratio_numba"] is None
    assert "ratio_numba" not in rows["jax-variants"]  # the peers fold one robot: no variant ratio
    assert out["peak_rss_mb"] > 0
    # every row records the process's peak RSS after it (the bench frees its memory between rows)
    so_far = [r["peak_rss_mb_so_far"] for r in out["results"]]
    assert all(0 < a <= b for a, b in zip(so_far, so_far[1:])) and so_far[-1] <= out["peak_rss_mb"]
    assert out["small_loop_bytes"] == 24 * 1024


def test_numpy_peer_prefix():
    """The README's rule: at most 2,000 samples, max(100, 200,000 / B) at large batches."""
    assert numpy_peer_samples(1, 1e-3) == 2000
    assert numpy_peer_samples(64, 1e-3) == 2000
    assert numpy_peer_samples(1024, 1e-3) == 196  # + sample 0: the bench's 197
    assert numpy_peer_samples(4096, 1e-3) == 100
    assert numpy_peer_samples(1, 0.01) == 628  # a trial shorter than the cap: all of it
    assert numpy_peer_samples(1, 1e-5, cap=500) == 500


def test_ur5_row_runs_the_preset_arm():
    """The n = 6 row's batch: the +experiment=ur5_sines arm, its two gain sets and three
    algorithms cycled over the batch (its timing is the bench's; no compile here)."""
    from jilc.bench.throughput import _ur5_batch

    robot, estimate, gains, algos, kwargs = _ur5_batch(8)
    assert robot.n == estimate.n == 6
    assert algos == ["bea", "co", "ilc", "bea", "co", "ilc", "bea", "co"]
    assert gains.Kp.shape == (8, 6, 6)
    assert set(kwargs) >= {"reference", "disturbance"}


def test_a_row_on_two_devices_runs_one_trial_per_call_whatever_pipeline_asks():
    """--pipeline applies to the rows on one device, as run_ilc pipelines only there."""
    from jilc.bench.throughput import bench_jax

    row = bench_jax(16, 0.01, repeat=1, devices=2, pipeline=4)
    assert (row["devices"], row["pipeline"], row["iterations"]) == (2, 1, 1)
    assert bench_jax(2, 0.01, repeat=1, devices=1, pipeline=4)["pipeline"] == 4
