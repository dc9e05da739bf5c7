"""The Hydra entry point of ``python -m jilc.calibrate`` (config ``conf/calibrate.yaml``).

Exit statuses as for ``python -m jilc``: 2 a bad config value (one line naming the
key, before any run), 130 SIGINT, 143 SIGTERM (rerun with ``resume=true`` and the
same ``hydra.run.dir`` to continue).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..cli import hydra_app, tool_task
from ...calibrate.families import family
from .job import STATE, run_calibration

__all__ = ["main", "cli"]


def _calibrate(plain: dict, outdir) -> None:
    from . import schema  # noqa: F401  (registers the structured config)

    if plain["ladder"]["enabled"]:
        from .ladder import run_ladder

        for name in plain["ladder"]["families"]:
            try:
                family(name)
            except ValueError as err:
                raise ValueError(f"ladder.{err}") from None
        for key in ("rerank", "rerank_discrete"):
            if plain["ladder"][key] < 1:
                raise ValueError(f"ladder.{key}: must be an integer >= 1, got {plain['ladder'][key]!r}")
        if plain["ladder"]["claim7_at_fine"] not in ("all", "decisive"):
            raise ValueError(f"ladder.claim7_at_fine: must be 'all' or 'decisive', got {plain['ladder']['claim7_at_fine']!r}")
        for key in ("screen", "screen_summary"):
            path = plain["ladder"].get(key)
            if path and not Path(path).is_file():
                raise ValueError(f"ladder.{key}: no file {path!r}")
        run_ladder(plain, outdir)
        return
    run_calibration(plain, outdir, json.dumps(plain["calibration"], sort_keys=True))


main = tool_task(_calibrate, lambda outdir: f"the variants done so far are in {outdir / STATE}; "
                 "rerun the same command with resume=true to continue")


def cli(argv=None) -> None:
    """``python -m jilc.calibrate [overrides]``."""
    from . import schema  # noqa: F401  (registers the structured config)

    hydra_app("calibrate", main, argv)
