"""Gain tuning by gradients through ILC iterations (``python -m jilc.tune``)."""

from .run import CheckSettings as CheckSettings
from .run import TuneResult as TuneResult
from .run import TuneSettings as TuneSettings
from .run import engine_table as engine_table
from .run import tune_gains as tune_gains
from .surrogate import SurrogateSettings as SurrogateSettings
