"""What a job writes and when it saves: histories.npz holds each run's last u and q
for small batches or on request (output.final_signals), and jilc.load and
``python -m jilc.report`` read either; the checkpoint callback is due every
output.checkpoint_every iterations, at least output.checkpoint_interval seconds apart."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from jilc.app import CONFIG_DIR, ROOT, ConfigError, build_experiment, run_job
from jilc.app.job import MAX_TRAJECTORY_RUNS, Checkpointer, checkpointer, final_signals
from jilc.app.report import report
from jilc.app.schema import typed_config
from jilc.results import load

TINY = ["sim.dt=0.05", "ilc.max_iterations=2", "gain_sets=[set1]", "output.progress=false", "output.rho=false",
        "output.figures=false"]


def _compose(overrides=()):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{ROOT}]"])
    return OmegaConf.to_container(cfg, resolve=True)


class _Exp:
    def __init__(self, batch):
        self.batch = batch


def test_final_signals_by_default_for_small_batches_only():
    cfg = typed_config(_compose(TINY))
    assert MAX_TRAJECTORY_RUNS == 64
    assert final_signals(cfg, _Exp(64)) and not final_signals(cfg, _Exp(65))
    for asked in (True, False):
        cfg["output"]["final_signals"] = asked
        assert final_signals(cfg, _Exp(1)) is asked and final_signals(cfg, _Exp(2048)) is asked


@pytest.fixture(scope="module")
def two_jobs(tmp_path_factory):
    """The same tiny job written with and without its final signals."""
    root = tmp_path_factory.mktemp("outputs")
    for name, flag in (("with", "true"), ("without", "false")):
        run_job(_compose([*TINY, f"output.final_signals={flag}"]), root / name)
    return root


def test_without_final_signals_the_histories_lack_only_u_and_q(two_jobs, capsys):
    a, b = load(two_jobs / "with"), load(two_jobs / "without")
    assert a["u"].shape == a["q"].shape == (2, 127, 3)
    assert set(a.arrays) - set(b.arrays) == {"u", "q"} and set(b.arrays) <= set(a.arrays)
    for key in b.arrays:
        np.testing.assert_array_equal(b[key], a[key], err_msg=key)
    assert a.runs == b.runs
    report(two_jobs / "without", figures=True)  # the report reads it, figures included
    out = capsys.readouterr().out
    assert "figures:" in out and "error_norm.png" in out
    assert not (two_jobs / "without" / "final_tracking.png").exists()  # the figure of q: not drawn


def test_the_checkpoint_is_due_every_so_many_iterations_and_seconds(tmp_path):
    saved = []
    c = Checkpointer(tmp_path / "c.npz", "fp", every=2, interval=0.0, writer=True)
    assert [c.due(k) for k in range(1, 6)] == [False, True, False, True, False]
    slow = Checkpointer(tmp_path / "c.npz", "fp", every=1, interval=3600.0, writer=True)
    assert not slow.due(1)  # an hour after the start at the earliest
    slow.last = time.monotonic() - 3601
    assert slow.due(1)
    slow({"next_k": np.asarray(1), "u": np.zeros((2, 1, 3))})
    assert (tmp_path / "c.npz").is_file() and not slow.due(2)  # the save restarts the clock
    assert not Checkpointer(tmp_path / "c.npz", "fp", every=0, interval=0.0, writer=True).due(1)
    # a multi-process run: the iteration count alone (its processes agree)
    assert Checkpointer(tmp_path / "c.npz", "fp", every=1, interval=3600.0, writer=True, processes=2).due(1)
    del saved


def test_a_negative_checkpoint_interval_is_named(tmp_path):
    cfg = typed_config(_compose([*TINY, "output.checkpoint_interval=-1"]))
    with pytest.raises(ConfigError, match=r"output.checkpoint_interval: must be >= 0 \[s\], got -1.0"):
        checkpointer(cfg, tmp_path)
    assert build_experiment(cfg).batch == 2


def test_a_job_records_what_its_checkpoints_cost(two_jobs, tmp_path):
    """summary.json's ``checkpoints``: the saves and the seconds from due to the end of each
    save, their share of the engine call (docs/reliability.md)."""
    c = Checkpointer(tmp_path / "c.npz", "fp", every=1, interval=0.0, writer=True)
    assert c.due(1)
    c._asked -= 0.25  # due was asked a quarter second before the save
    c({"next_k": np.asarray(1), "u": np.zeros((2, 1, 3))})
    rec = c.record(10.0)
    assert rec["saves"] == 1 and 0.25 <= rec["seconds"] < 5 and rec["share"] == pytest.approx(rec["seconds"] / 10)
    s = load(two_jobs / "with").summary["checkpoints"]  # TINY: 2 iterations, the default 60 s interval
    assert s["saves"] == 0 and s["seconds"] == 0.0 and s["interval_s"] == 60.0
    run_job(_compose([*TINY, "output.checkpoint_interval=0"]), tmp_path / "every")
    s = load(tmp_path / "every").summary["checkpoints"]
    assert s["saves"] >= 1 and s["seconds"] > 0 and 0 < s["share"] < 1
