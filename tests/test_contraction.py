"""rho of condition (2.4): the default estimate reproduces the paper's 0.9282 (3.5)."""

import numpy as np
import pytest

import jilc
from jilc.model.contraction import contraction_factor, contraction_norm

PAPER_RHO = 0.9282
RHO_TOL = 5e-4


@pytest.mark.slow
def test_default_estimate_gives_paper_rho():
    rho = contraction_factor(jilc.paper_robot(), jilc.paper_estimate())
    assert abs(rho - PAPER_RHO) <= RHO_TOL, rho


@pytest.mark.slow
def test_exact_estimate_gives_zero():
    robot = jilc.paper_robot()
    assert contraction_factor(robot, robot) < 1e-12


@pytest.mark.slow
def test_refined_maximum_beats_dense_random_search_on_nonuniform_estimate():
    """A q-dependent case: the grid + Adam result is at least the best of 200k random
    points and is attained at some point of the box (it is not an overestimate)."""
    robot = jilc.paper_robot()
    estimate = jilc.paper_estimate(mass_scale=(1.5, 1.5, 2.0))
    rho = contraction_factor(robot, estimate)
    q = np.random.default_rng(1).uniform(-2 * np.pi, 2 * np.pi, size=(200_000, 3))
    sampled = float(np.max(contraction_norm(robot, estimate, q)))
    assert rho >= sampled - 1e-12
    assert rho <= sampled * (1 + 1e-3)
