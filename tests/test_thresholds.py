"""The engine's thresholds (jilc.engine.thresholds): one line each, naming what it
trades and a test or bench row; docs/performance.md explains each; each governs one
choice, so changing one leaves the others' choices as they were."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import jilc
from jilc.engine import batch as batch_module
from jilc.engine import planner, thresholds
from jilc.engine.batch import prepare

ROOT = Path(__file__).resolve().parents[1]
SOURCE = Path(thresholds.__file__).read_text()
PERFORMANCE = (ROOT / "docs" / "performance.md").read_text()
CPU2 = planner.Machine(devices=2, processes=1, cpu=True, memory=planner.Available(shared=2 ** 40))


def _lines() -> dict:
    """{name: its source line} of every module-level constant."""
    lines = SOURCE.splitlines()
    out = {}
    for node in ast.parse(SOURCE).body:
        if isinstance(node, ast.Assign) and node.targets[0].id.isupper():
            assert node.lineno == node.end_lineno, node.targets[0].id  # one line
            out[node.targets[0].id] = lines[node.lineno - 1]
    return out


def test_each_threshold_is_one_line_with_what_it_trades_and_where_it_is_checked():
    lines = _lines()
    assert sorted(lines) == sorted(thresholds.__all__)
    for name, line in lines.items():
        what, where = line.split("#", 1)[1].rsplit(";", 1)
        assert len(what.split()) >= 4, name
        tests = re.findall(r"test_\w+\.py", where)
        assert tests or "bench" in where or "paper table" in where, name
        for test in tests:
            assert (ROOT / "tests" / test).is_file(), (name, test)


def test_docs_performance_explains_every_threshold_with_its_value():
    for name in thresholds.__all__:
        assert f"`{name}" in PERFORMANCE, name
    assert (thresholds.UNROLL_SUBSTEPS, thresholds.CHUNK, thresholds.SMALL_BATCH, thresholds.SMALL_CHUNK,
            thresholds.UPDATE_BLOCK) == (2, 256, 4, 16, 64)
    assert (thresholds.SLICE_BYTES, thresholds.PIPELINE_BATCH, thresholds.PIPELINE_RUNS,
            thresholds.PIPELINE_BYTES) == (512, 4, 32, 2 ** 30)
    assert (thresholds.SHARD_BATCH, thresholds.QUEUE_RUNS, thresholds.HOIST_RUNS, thresholds.HOIST_BYTES) == (
        5, 4, 8, 24 * 1024)
    assert (thresholds.ALIAS_BYTES, thresholds.ALIAS_PAD_RUNS, thresholds.ALIAS_MIN_RUNS,
            thresholds.RECORD_GRID_BYTES) == (4096, 8, 1024, 128 * 2 ** 20)


def _chunk(B: int) -> int:
    gains = jilc.stack_gains([jilc.paper_gains("set1")] * B)
    return prepare(jilc.paper_robot(), jilc.paper_estimate(), gains, ["bea"] * B, dt=1e-2).st.chunk


def test_the_chunk_the_pipeline_and_the_shards_have_bounds_of_their_own(monkeypatch):
    """SHARD_BATCH was SMALL_BATCH + 1 and the pipeline's bound SMALL_BATCH: now each
    choice moves with its own threshold only."""
    def choices():
        return ([_chunk(B) for B in (4, 5)], [planner.pipeline_width(B, 1, 0) for B in (4, 5)],
                [planner.shards(B, None, CPU2) for B in (3, 5)])

    assert choices() == ([16, 256], [8, 1], [1, 2])
    monkeypatch.setattr(batch_module, "SMALL_BATCH", 5)
    assert choices() == ([16, 16], [8, 1], [1, 2])
    monkeypatch.undo()
    monkeypatch.setattr(planner, "PIPELINE_BATCH", 5)
    assert choices() == ([16, 256], [8, 6], [1, 2])
    monkeypatch.undo()
    monkeypatch.setattr(planner, "SHARD_BATCH", 3)
    assert choices() == ([16, 256], [8, 1], [2, 2])
