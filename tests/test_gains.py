"""Gain sets (jilc.engine.gains): the paper's sets, stacking, and the one-line errors of
bad gains and algorithms."""

import numpy as np
import pytest

import jilc
from tests.test_ilc import SET1, _single


def test_gains_shapes_and_paper_sets():
    g3 = jilc.paper_gains("set3")
    np.testing.assert_array_equal(np.diag(g3.Kp), [100, 120, 130])
    np.testing.assert_array_equal(np.diag(g3.Lv), [15, 20, 45])
    stacked = jilc.stack_gains([SET1, g3])
    assert stacked.Kp.shape == (2, 3, 3)
    with pytest.raises(ValueError, match="gain_set"):
        jilc.paper_gains("set9")
    with pytest.raises(ValueError, match="gains.Kp"):
        _single("bea", gains=jilc.Gains(np.ones(4), *SET1[1:]), max_iterations=1)
    with pytest.raises(ValueError, match="algorithm"):
        _single("pid", max_iterations=1)
