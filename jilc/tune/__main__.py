"""``python -m jilc.tune``: per-joint gains tuned through differentiable ILC iterations."""

from .cli import cli

if __name__ == "__main__":
    cli()
