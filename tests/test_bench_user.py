"""The user-level bench (jilc.bench.user): a command's wall time, peak RSS and load,
a failing command named with its stderr; the committed before/after file renders on
the Performance page with every row it cites."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from jilc.bench.user import ROWS, timed

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("jilc_docs_hooks", ROOT / "docs" / "hooks.py")
hooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hooks)


def test_a_command_is_timed_with_its_peak_rss(tmp_path):
    row = timed(["-c", "import numpy; a = numpy.ones(50_000_000); print(a.sum())"], tmp_path)
    assert row["wall_s"] > 0 and row["peak_rss_mb"] > 300  # the 400 MB array
    assert row["stdout_tail"].strip() == "50000000.0" and len(row["load_before"]) == 3
    with pytest.raises(RuntimeError, match="exit status 3"):
        timed(["-c", "import sys; sys.exit(3)"], tmp_path)


def test_the_committed_user_rows_render_before_and_after():
    out = json.loads((ROOT / "docs" / "results" / "bench_user.json").read_text())
    src = hooks.user_source()
    for side in ("before", "after"):
        assert {r["row"] for r in out[side]["user"]} <= {f"user-{name}" for name in ROWS}
    table = src["table"]
    assert table.count("\n") == 5 and "target" in table.splitlines()[0]
    grid = src["after"]["grid"]
    assert 0 < grid["utilisation"] <= 1 and grid["engine_s"] < grid["wall_s"]
    assert f"{grid['wall_s']:.0f} s" in table
    assert hooks.render("{{ user.after.grid.utilisation:.1% }}") == f"{grid['utilisation']:.1%}"


def test_the_grids_cut_share_is_under_the_issues_20_percent_and_adds_up():
    """The page: the grid row's cut share from the recorded trials is the stream's own
    count, split into chunk rounding and waiting, and under 20 % (so not reclaimed)."""
    grid = hooks.user_source()["after"]["grid"]
    trials, lanes = grid["cut_from_trials"], grid["lanes"]
    assert trials["cut_samples"] == lanes["cut_samples"]
    assert trials["own_samples"] + trials["cut_samples"] == lanes["run_samples"]
    assert trials["rounding_share"] + trials["waiting_share"] == pytest.approx(trials["cut_share"])
    assert 0 < trials["cut_share"] < 0.2
    # at most chunk - 1 samples of rounding per trial of a run
    assert trials["rounding_samples"] < (trials["chunk"] - 1) * lanes["run_trials"]


def test_the_targets_table_states_each_target_its_factor_and_bound():
    src = hooks.user_source()
    t, table = src["targets"], src["targets_table"]
    assert {"grid", "utilisation", "calibration", "sweep"} <= set(t)
    for name, x in t.items():
        assert x["factor"] == pytest.approx(x["target"] / x["measured"] if name != "grid" else x["measured"] / 35.0)
        assert (f"missed by {x['factor']:.2f}×" if x["factor"] > 1 else "met") in table
    u = t["utilisation"]
    # the replay of the refill from the trial counts is the stream's measured utilisation
    assert u["queue_order"] == pytest.approx(src["after"]["grid"]["utilisation"], abs=1e-12)
    assert u["queue_order"] < 0.9 < u["longest_first"] <= u["ceiling"] <= 1  # the page: longest first would pass
    g = t["grid"]
    assert g["engine_s"] + g["outside_engine_s"] == pytest.approx(g["measured"])
    if "calls_s" in g:  # the engine call is its first call, the other calls and the host's work between them
        assert 0 < g["host_s"] < g["calls_s"] and g["own_s"] < g["calls_s"]
        assert g["first_call_s"] + g["calls_s"] + g["host_s"] == pytest.approx(g["engine_s"])
    w = t["sweep"]
    if "ceiling" in w:
        assert w["measured"] < w["ceiling"]
    c = t["calibration"]
    if "ceiling" in c:
        assert c["measured"] < c["ceiling"]
    r = t.get("lane_rate", {})
    if "needed_us" in r:  # 1,024 runs on 2 cores at 3e7 trial-steps/s: 68 µs a sample on each
        assert r["needed_us"] == pytest.approx(1024 * 2 / 3e7 * 1e6) and r["needed_us"] < r["us_per_step"]


def test_the_calibrations_profile_on_the_performance_page_adds_up():
    """docs/performance.md: the calibration's engine calls and its variants' models make up
    its evaluation, and the engine alone is most but not all of it (bench_user.json)."""
    import json
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    split = json.loads((root / "docs" / "results" / "bench_user.json").read_text())["calibration_split"]
    assert split["engine_s"] + split["models_s"] <= split["evaluate_s"] + 0.2 <= split["total_s"] + 0.2
    assert 0.5 < split["engine_s"] / split["total_s"] < 0.9 and split["models_s"] > 0.1 * split["total_s"]
    page = (root / "docs" / "performance.md").read_text()
    assert "{{ user.json.calibration_split.models_s }}" in page and "{{ user.json.calibration_split.engine_s }}" in page


def test_the_checkpoints_share_at_the_default_interval_is_under_five_percent():
    """docs/reliability.md: one save of the grid's state, and the bound on the saves' share of
    a long job at the default 60 s interval (the issue's 5 % of the engine's time)."""
    import json
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    c = json.loads((root / "docs" / "results" / "bench_user.json").read_text())["checkpoint_cost"]
    assert c["saves"] >= 2 and c["per_save_s"] == pytest.approx(c["seconds"] / c["saves"], rel=1e-3)
    assert c["share"] == pytest.approx(c["seconds"] / c["engine_s"], rel=1e-2)
    assert c["share_bound_at_default"] == pytest.approx(c["per_save_s"] / (60 + c["per_save_s"]), rel=1e-3)
    assert c["share_bound_at_default"] < 0.05 and c["default_interval_s"] == 60.0
    from omegaconf import OmegaConf  # the interval the bound assumes is the default

    from jilc.app.schema import Config

    assert OmegaConf.structured(Config).output.checkpoint_interval == 60.0
