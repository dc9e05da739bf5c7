"""The paper's experiment: 3 gain sets x BEA, CO, disturbance on, dt = 1e-3, one batch."""

import numpy as np
import pytest

import jilc

SETS = ("set1", "set2", "set3")


@pytest.fixture(scope="module")
def paper():
    gains = jilc.stack_gains([jilc.paper_gains(s) for s in SETS for _ in range(2)])
    algos = ["bea", "co"] * 3
    return jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dt=1e-3)


def test_all_six_runs_converge_within_100_iterations(paper):
    assert paper.converged.all() and not paper.diverged.any()
    assert (paper.iterations < 100).all()
    # the goal trial ran to T and is below mu on every joint (the disturbance is on)
    final = paper.final_max_abs_error
    assert (final < 0.005).all()
    last = paper.iterations
    assert not paper.cut[np.arange(6), last].any()
    print("\niterations", paper.iterations.tolist(), "cut trials", paper.cut_trials.tolist())


def test_co_needs_fewer_iterations_than_bea_for_every_set(paper):
    """Paper claim 1."""
    it = paper.iterations.reshape(3, 2)
    assert (it[:, 1] < it[:, 0]).all(), it


def test_bea_error_norm_is_capped_at_eps(paper):
    """Fig. 3: cut BEA trials stop on the hypercylinder, ||e|| within one step of eps."""
    bea = paper.error_norm_max[0::2]
    cut = paper.cut[0::2]
    assert (bea[cut] >= 0.3).all() and (bea[cut] < 0.31).all()
    co_cut = paper.cut[1::2]
    assert (paper.error_norm_max[1::2][co_cut] > 0.3).any()  # CO allows larger deviations
