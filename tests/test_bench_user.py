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
