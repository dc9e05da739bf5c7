"""The Hydra entry point of ``python -m jilc.tune`` (config ``conf/tune.yaml``).

Exit statuses as for ``python -m jilc``: 2 a bad config value (one line naming the
key, before any run), 130 SIGINT, 143 SIGTERM (a tuning leaves complete files or none).
"""

from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path

from ..app.cli import EXIT_CONFIG, EXIT_SIGNAL, Interrupted, hydra_app, raise_interrupted
from .job import run_tuning

__all__ = ["main", "cli"]


def main(cfg) -> None:
    """Hydra task function: the config becomes a plain dict here."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    outdir = Path(HydraConfig.get().runtime.output_dir)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, raise_interrupted)
    plain = OmegaConf.to_container(cfg, resolve=True)
    try:
        run_tuning(plain, outdir)
    except ValueError as err:  # every bad value names its key (ConfigError is one)
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    except Interrupted as err:
        print(f"\ninterrupted ({err}); rerun the same command to tune again", file=sys.stderr)
        sys.exit(EXIT_SIGNAL[str(err)])


def cli(argv=None) -> None:
    """``python -m jilc.tune [overrides]``."""
    from . import schema  # noqa: F401  (registers the structured config)

    hydra_app("tune", main, argv)
