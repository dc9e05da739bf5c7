"""The Hydra app: config schema -> Experiment -> job -> files; the console; sweeps; the CLI.

Layout: :mod:`.paths` (conf/, sweeps/), :mod:`.schema` (types and defaults),
:mod:`.errors` (ConfigError, engine names -> config keys), :mod:`.experiment`
(config -> plain arrays), :mod:`.checkpoint`, :mod:`.job` (one job -> a run
directory), :mod:`.console` (table, progress bar), :mod:`.sweep` (sweep_summary.csv,
the Hydra callback), :mod:`.cli` (``python -m jilc``). Only this package sees Hydra.
"""

from .cli import cli as cli
from .console import Progress as Progress
from .console import format_table as format_table
from .errors import ConfigError as ConfigError
from .experiment import Experiment as Experiment
from .experiment import build_experiment as build_experiment
from .job import run_job as run_job
from .paths import CONFIG_DIR as CONFIG_DIR
from .paths import ROOT as ROOT
from .paths import SWEEPS_DIR as SWEEPS_DIR
from .schema import typed_config as typed_config
from .sweep import AggregateSweep as AggregateSweep
from .sweep import aggregate_sweep as aggregate_sweep
