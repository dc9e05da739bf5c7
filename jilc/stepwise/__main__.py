"""``python -m jilc.stepwise``: the job's runs learned step by step on MuJoCo (entry point: jilc/app/mujoco.py)."""

from ..app.mujoco import cli

if __name__ == "__main__":
    cli()
