"""The benchmark runs and prints its JSON schema (timings themselves are not asserted)."""

import json
import subprocess
import sys


def test_bench_json_schema():
    proc = subprocess.run(
        [sys.executable, "-m", "jilc.bench", "--batch", "2", "--dt", "0.01", "--single-dt", "0",
         "--paper-dt", "0", "--numpy-batch", "2", "--variant-batch", "2", "--repeat", "1", "--iterations", "2", "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(out) >= {"results", "paper_table_s", "peak_rss_mb"}
    impls = {r["impl"] for r in out["results"]}
    assert impls == {"jax", "jax-variants", "numpy"}
    for r in out["results"]:
        assert set(r) >= {"impl", "batch", "dt", "substeps", "dtype", "devices", "trial_steps_per_s",
                          "s_per_iteration", "compile_s"}
        assert r["trial_steps_per_s"] > 0 and r["batch"] == 2
        if r["impl"] == "jax":
            assert r["iterations"] == 2
    assert out["peak_rss_mb"] > 0
