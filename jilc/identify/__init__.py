"""Identification of the learning operator: the estimate's inertial parameters fitted to
trial data, and ILC that switches to it (``python -m jilc.identify``;
docs/model.md#11-identification-of-the-learning-operator).

``jilc.identify(...)`` is :func:`jilc.identify.fit.identify`: this module is callable, so
that the function and the package of the same name (its submodules, ``python -m
jilc.identify``) are one object and neither shadows the other.
"""

import sys
import types

from .fit import Identification as Identification
from .fit import identify as identify
from .fit import structural_rank as structural_rank
from .switch import SwitchResult as SwitchResult
from .switch import run_with_identification as run_with_identification
from .trials import Samples as Samples
from .trials import trial_samples as trial_samples
from .trials import window as window


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        return identify(*args, **kwargs)


_CallableModule.__call__.__doc__ = identify.__doc__
sys.modules[__name__].__class__ = _CallableModule
