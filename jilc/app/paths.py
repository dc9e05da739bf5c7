"""Where the app's files are: conf/ and sweeps/ of the checkout (``pip install -e .``)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the checkout: jilc/app/paths.py -> ../..
CONFIG_DIR = ROOT / "conf"  # the config groups (Hydra's primary config path)
SWEEPS_DIR = ROOT / "sweeps"  # multirun presets, group `sweeps` (+sweeps=NAME); ROOT is on the search path


def own_searchpath() -> str:
    """The override :func:`hydra_argv` adds: the checkout on Hydra's search path."""
    return f"hydra.searchpath=[file://{ROOT}]"


def without_own_searchpath(argv) -> list:
    """``argv`` less the override :func:`hydra_argv` added (a recorded command as typed)."""
    return [a for a in argv if a != own_searchpath()]


def hydra_argv(argv) -> list:
    """``argv`` with conf/ and sweeps/ on Hydra's search path (``hydra.searchpath``).

    Hydra's argparse takes the overrides as one run of positional arguments, so the
    search path goes right after the last override (or first, if there is none):
    ``--cfg hydra`` or ``--help`` after the overrides keep working.
    """
    argv = list(argv)
    if any(a.startswith("hydra.searchpath") for a in argv):
        return argv
    extra = own_searchpath()
    overrides = [i for i, a in enumerate(argv) if not a.startswith("-") and "=" in a]
    at = overrides[-1] + 1 if overrides else 0
    return argv[:at] + [extra] + argv[at:]
