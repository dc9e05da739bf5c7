"""Calibration: which of the paper's unknowns reproduce its results (``python -m jilc.calibrate``)."""

from .run import Settings as Settings
from .run import calibrate as calibrate
from .run import evaluate as evaluate
from .score import score as score
from .space import Range as Range
from .space import Space as Space
