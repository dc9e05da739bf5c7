"""Calibration: which of the paper's unknowns reproduce its results (``python -m jilc.calibrate``)."""

from .families import FAMILIES as FAMILIES
from .families import RELAXATIONS as RELAXATIONS
from .families import Family as Family
from .ladder import choose_default as choose_default
from .ladder import climb_family as climb_family
from .run import Settings as Settings
from .run import calibrate as calibrate
from .run import evaluate as evaluate
from .score import CLAIM_NAMES as CLAIM_NAMES
from .score import score as score
from .space import Range as Range
from .space import Space as Space
