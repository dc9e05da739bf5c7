"""The Hydra app: config -> experiment -> job -> files, and sweep aggregation."""

from .job import *  # noqa: F401,F403  (transitional: split into one concern per file)
from .job import AggregateSweep, ConfigError, build_experiment, cli, run_job  # noqa: F401
