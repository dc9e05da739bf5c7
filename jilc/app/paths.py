"""Where the app's files are: conf/ and sweeps/ of the checkout (``pip install -e .``)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the checkout: jilc/app/paths.py -> ../..
CONFIG_DIR = ROOT / "conf"  # the config groups (Hydra's primary config path)
SWEEPS_DIR = ROOT / "sweeps"  # multirun presets, group `sweeps` (+sweeps=NAME); ROOT is on the search path
