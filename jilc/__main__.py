"""``python -m jilc``: the paper's experiment (Hydra app; see conf/config.yaml)."""

from .app.cli import cli

if __name__ == "__main__":
    cli()
