"""``python -m jilc.identify``: ILC switched to the estimate identified from its first trials."""

from .cli import cli

if __name__ == "__main__":
    cli()
