"""The Hydra entry point of ``python -m jilc.calibrate`` (config ``conf/calibrate.yaml``).

Exit statuses as for ``python -m jilc``: 2 a bad config value (one line naming the
key, before any run), 130 SIGINT, 143 SIGTERM (rerun with ``resume=true`` and the
same ``hydra.run.dir`` to continue).
"""

from __future__ import annotations

import json
import logging
import signal
import sys
from pathlib import Path

from ..app.cli import EXIT_CONFIG, EXIT_SIGNAL, Interrupted, hydra_app, raise_interrupted
from .job import STATE, run_calibration

__all__ = ["main", "cli"]

def main(cfg) -> None:
    """Hydra task function: the config becomes a plain dict here."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from . import schema  # noqa: F401  (registers the structured config)

    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    outdir = Path(HydraConfig.get().runtime.output_dir)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, raise_interrupted)
    plain = OmegaConf.to_container(cfg, resolve=True)
    fingerprint = json.dumps(plain["calibration"], sort_keys=True)
    try:
        run_calibration(plain, outdir, fingerprint)
    except ValueError as err:  # every bad value names its key
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    except Interrupted as err:
        print(f"\ninterrupted ({err}); the variants done so far are in {outdir / STATE}; "
              "rerun the same command with resume=true to continue", file=sys.stderr)
        sys.exit(EXIT_SIGNAL[str(err)])


def cli(argv=None) -> None:
    """``python -m jilc.calibrate [overrides]``."""
    from . import schema  # noqa: F401  (registers the structured config)

    hydra_app("calibrate", main, argv)
