"""Multiruns: sweep_summary.csv over a sweep's jobs, the Hydra callback, the presets' help.

The swept keys are read from the sweep's own ``multirun.yaml`` (Hydra writes it):
the sweeper's params (a preset of sweeps/) and the sweeps of the command line. Each
becomes a column, with the value each job ran with.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from ..results.rows import table_rows, write_csv
from ..results.run_dir import find_runs, load
from .paths import SWEEPS_DIR

__all__ = ["FAILED", "SWEEP_SUMMARY", "swept_keys", "aggregate_sweep", "AggregateSweep", "presets_help"]

log = logging.getLogger("jilc")

FAILED = "failed.json"  # a job whose config was refused: {"error", "config"}
SWEEP_SUMMARY = "sweep_summary.csv"


def swept_keys(sweep_dir) -> list:
    """The keys the multirun in ``sweep_dir`` sweeps (none without its multirun.yaml)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    path = Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return []
    hydra = OmegaConf.load(path).hydra
    params = hydra.sweeper.get("params")  # None without a preset: only the command line sweeps
    params = OmegaConf.to_container(params) if params else {}
    overrides = [f"{k}={v}" for k, v in params.items()] + list(hydra.overrides.task)
    parsed = OverridesParser.create().parse_overrides(overrides)
    return list(dict.fromkeys(o.key_or_group for o in parsed if o.is_sweep_override()))


def _lookup(cfg: dict, dotted: str):
    node = cfg
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return json.dumps(node) if isinstance(node, (list, dict)) else node


def _job_order(path: Path) -> tuple:
    return tuple((0, int(p), "") if p.isdigit() else (1, 0, p) for p in path.parts)


def aggregate_sweep(sweep_dir) -> Path | None:
    """Write ``sweep_summary.csv``: one row per run of every finished job under
    ``sweep_dir`` (the swept keys as columns), and one per failed job."""
    sweep_dir = Path(sweep_dir)
    keys = swept_keys(sweep_dir)
    rows = []
    for job in sorted(find_runs(sweep_dir), key=lambda p: _job_order(p.relative_to(sweep_dir))):
        try:
            data = load(job)
        except (OSError, ValueError) as err:  # a broken job does not stop the aggregation
            log.warning("skipping %s: %s", job, err)
            continue
        swept = {k: _lookup(data.summary.get("config", {}), k) for k in keys}
        for row in table_rows(data.runs):
            rows.append({"job": str(job.relative_to(sweep_dir)), "status": "ok", **swept, **row,
                         "rho": data.summary.get("rho"), "wall_time_s": data.summary.get("wall_time_s")})
    for failed in sorted(sweep_dir.rglob(FAILED), key=lambda p: _job_order(p.relative_to(sweep_dir))):
        try:
            info = json.loads(failed.read_text())
        except (OSError, ValueError) as err:
            info = {"error": f"unreadable {FAILED}: {err}"}
        rows.append({"job": str(failed.parent.relative_to(sweep_dir)), "status": "failed",
                     **{k: _lookup(info.get("config", {}), k) for k in keys}, "error": info.get("error")})
    return write_csv(sweep_dir / SWEEP_SUMMARY, rows) if rows else None


try:  # the sweep callback is only needed (and importable) where Hydra is
    from hydra.experimental.callback import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object


class AggregateSweep(_Callback):
    """Hydra callback (conf/config.yaml): after a multirun, write its sweep_summary.csv."""

    def on_multirun_end(self, config, **kwargs) -> None:
        path = aggregate_sweep(config.hydra.sweep.dir)
        if path is not None:
            print(f"sweep summary: {path}")


def presets_help() -> str:
    """The sweep presets of sweeps/ for ``--help``: name, first comment line, swept values."""
    from omegaconf import OmegaConf

    lines = []
    for path in sorted(SWEEPS_DIR.glob("*.yaml")):
        comments = [ln.lstrip("# ").rstrip(":") for ln in path.read_text().splitlines()
                    if ln.startswith("#") and "@package" not in ln]
        params = OmegaConf.to_container(OmegaConf.load(path)).get("hydra", {}).get("sweeper", {}).get("params", {})
        lines.append(f"  {path.stem:<12} {comments[0] if comments else ''}")
        lines += [f"  {'':<12}   {k} = {v}" for k, v in params.items()]
    return "\n".join(lines)
