"""The Hydra entry point of ``python -m jilc.calibrate`` (config ``conf/calibrate.yaml``).

Exit statuses as for ``python -m jilc``: 2 a bad config value (one line naming the
key, before any run), 130 SIGINT, 143 SIGTERM (rerun with ``resume=true`` and the
same ``hydra.run.dir`` to continue).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
from pathlib import Path

from ..app.cli import EXIT_CONFIG, Interrupted, compose_error
from ..app.paths import CONFIG_DIR, hydra_argv
from .job import STATE, run_calibration

__all__ = ["main", "cli"]

_EXIT_SIGNAL = {"SIGINT": 128 + signal.SIGINT, "SIGTERM": 128 + signal.SIGTERM}


def _raise_interrupted(signum, frame):
    raise Interrupted(signal.Signals(signum).name)


def main(cfg) -> None:
    """Hydra task function: the config becomes a plain dict here."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from . import schema  # noqa: F401  (registers the structured config)

    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    outdir = Path(HydraConfig.get().runtime.output_dir)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _raise_interrupted)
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
        sys.exit(_EXIT_SIGNAL[str(err)])


def cli(argv=None) -> None:
    """``python -m jilc.calibrate [overrides]``."""
    import hydra
    import jax

    from ..engine.parallel import use_host_devices
    from . import schema  # noqa: F401

    use_host_devices()
    jax.config.update("jax_enable_x64", True)
    sys.argv = [sys.argv[0]] + hydra_argv(sys.argv[1:] if argv is None else argv)
    user_wants_traceback = os.environ.get("HYDRA_FULL_ERROR") == "1"
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        hydra.main(config_path=str(CONFIG_DIR), config_name="calibrate", version_base="1.3")(main)()
    except Exception as ex:
        message = None if user_wants_traceback else compose_error(ex)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
