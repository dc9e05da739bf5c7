"""Model variants as batch members, disturbance placements, CO margins and excursions:
each against a loop of single runs or the NumPy reference."""

import math

import numpy as np
import pytest

import jilc
from jilc.bench import numpy_ref as nr
from jilc.engine.iteration import compile_count
from jilc.model.robot import stack_robots, take_robot
from jilc.model.variants import rho_on_grid, scale_to_rho, with_link_errors

DT = 2e-2
N = int(round(2 * math.pi / DT))
REF_RTOL = 1e-9  # the JAX engine vs the NumPy reference
BATCH_RTOL = 1e-12  # a batch vs a loop of single runs
ROBOT = jilc.paper_robot()
SET1 = jilc.paper_gains("set1")


def _variants():
    robots = stack_robots([jilc.paper_robot(r) for r in (0.02, 0.035, 0.01)])
    estimates = with_link_errors(robots, mass_scale=[[1.9, 1.9, 1.9], [1.0, 1.2, 0.6], [0.7, 1.5, 1.1]],
                                 com_scale=[[1, 1, 1], [1.1, 0.9, 1.0], [1.0, 1.0, 0.8]],
                                 inertia_scale=[[1.9, 1.9, 1.9], [0.5, 2.0, 1.0], [1.0, 1.0, 1.3]])
    return robots, estimates


@pytest.mark.slow
def test_model_variants_in_one_batch_equal_single_runs_without_recompiling():
    robots, estimates = _variants()
    kw = dict(dt=DT, max_iterations=4, eps=0.6)
    algos = ["bea", "co", "ilc"]
    batch = jilc.run_ilc(robots, estimates, SET1, algos, **kw)
    for b in range(3):
        one = jilc.run_ilc(take_robot(robots, b), take_robot(estimates, b), SET1, algos[b], **kw)
        np.testing.assert_array_equal(batch.cut[b], one.cut[0])
        np.testing.assert_allclose(batch.max_abs_error[b], one.max_abs_error[0], rtol=BATCH_RTOL)
        np.testing.assert_allclose(batch.u[b], one.u[0], rtol=BATCH_RTOL, atol=1e-12)
    # new values of the per-run fields reuse the compiled program (fields that all runs
    # share are constants of the code: a new shared value compiles anew)
    before = compile_count()
    jilc.run_ilc(robots._replace(inertias=robots.inertias * 1.01), estimates._replace(
        masses=estimates.masses * 0.99), SET1, algos, **kw)
    assert compile_count() == before
    jilc.run_ilc(robots._replace(masses=robots.masses * 1.01), estimates, SET1, algos, **kw)
    assert compile_count() > before


@pytest.mark.slow
def test_a_variant_matches_the_numpy_reference():
    robots, estimates = _variants()
    r, e = take_robot(robots, 1), take_robot(estimates, 1)
    batch = jilc.run_ilc(robots, estimates, SET1, "bea", dt=DT, max_iterations=3, mu=1e-12, eps=0.6)
    ref = nr.run(r, e, *SET1, dt=DT, algorithm="bea", max_iterations=3, mu=1e-12, eps=0.6)
    np.testing.assert_array_equal(batch.cut[1], ref["cut"])
    np.testing.assert_allclose(batch.max_abs_error[1], ref["max_abs_error"], rtol=REF_RTOL)
    np.testing.assert_allclose(batch.u[1], ref["u_last"], rtol=0, atol=REF_RTOL * np.abs(ref["u_last"]).max())


@pytest.mark.slow
@pytest.mark.parametrize("placement", ["torque", "acceleration", "output"])
def test_disturbance_placements_match_the_numpy_reference(placement):
    scale = 0.05 if placement == "output" else 1.0
    est = jilc.paper_estimate()
    res = jilc.run_ilc(ROBOT, est, SET1, ["bea", "co"], dt=DT, max_iterations=3, mu=1e-12,
                       disturbance_scale=scale, disturbance_placement=placement)
    for b, algo in enumerate(["bea", "co"]):
        ref = nr.run(ROBOT, est, *SET1, dt=DT, algorithm=algo, max_iterations=3, mu=1e-12,
                     disturbance_scale=scale, placement=placement)
        np.testing.assert_array_equal(res.cut[b], ref["cut"])
        np.testing.assert_allclose(res.max_abs_error[b], ref["max_abs_error"], rtol=REF_RTOL)
        np.testing.assert_allclose(res.u[b], ref["u_last"], rtol=0, atol=REF_RTOL * np.abs(ref["u_last"]).max())
    # the placements differ from each other (the comparison can see it)
    other = jilc.run_ilc(ROBOT, est, SET1, ["bea", "co"], dt=DT, max_iterations=3, mu=1e-12,
                         disturbance_scale=scale, disturbance_placement="torque" if placement != "torque" else "output")
    assert np.abs(other.max_abs_error - res.max_abs_error).max() > 1e-6


@pytest.mark.slow
def test_mixed_placements_in_one_batch_equal_single_placements():
    kw = dict(dt=DT, max_iterations=3, disturbance_scale=[1.0, 1.0, 0.05])
    places = ["torque", "acceleration", "output"]
    mixed = jilc.run_ilc(ROBOT, jilc.paper_estimate(), jilc.stack_gains([SET1] * 3), "bea",
                         disturbance_placement=places, **kw)
    for b, p in enumerate(places):
        one = jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, "bea", dt=DT, max_iterations=3,
                           disturbance_scale=kw["disturbance_scale"][b], disturbance_placement=p)
        np.testing.assert_allclose(mixed.max_abs_error[b], one.max_abs_error[0], rtol=BATCH_RTOL)


def test_the_output_disturbances_derivatives_are_the_hand_derived_ones():
    import jax

    t = np.linspace(0.0, 2 * np.pi, 7)
    eta, d1, d2 = nr.disturbance_derivatives(t)
    with jax.enable_x64(True):
        f = lambda s: jilc.disturbance(s)[..., 0] + 2 * jilc.disturbance(s)[..., 1] + 3 * jilc.disturbance(s)[..., 2]
        g = jax.vmap(jax.grad(f))(t)
        gg = jax.vmap(jax.grad(jax.grad(f)))(t)
    np.testing.assert_allclose(g, d1 @ [1, 2, 3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gg, d2 @ [1, 2, 3], rtol=1e-12, atol=1e-12)


def test_co_margin_sets_the_default_box():
    res = jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, "co", dt=DT, max_iterations=1, co_margin=0.1)
    np.testing.assert_allclose(res.q_max[0], [4.1, 2.1, 0.9], atol=1e-6)
    with pytest.raises(ValueError, match="co_margin: must be finite and > 0"):
        jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, "co", dt=DT, co_margin=-0.1)
    with pytest.raises(ValueError, match="co_margin: give the CO box"):
        jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, "co", dt=DT, co_margin=0.1,
                     bounds=(-np.full(3, 5.0), np.full(3, 5.0)))


@pytest.mark.slow
def test_excursions_match_the_numpy_reference_trajectories():
    """The worst excursion outside the hypercylinder and the box, per trial, recomputed
    from the NumPy reference's recorded errors and outputs."""
    algos = ["bea", "co", "ilc"]
    res = jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, algos, dt=DT, max_iterations=3, mu=1e-12)
    for b, algo in enumerate(algos):
        ref = nr.run(ROBOT, jilc.paper_estimate(), *SET1, dt=DT, algorithm=algo, max_iterations=3, mu=1e-12)
        for k, trial in enumerate(ref["trials"]):
            ex = nr.excursions(trial, 0.3, res.q_min[b], res.q_max[b])
            for region in ("cylinder", "box"):
                excess, samples, joint = ex[region]
                assert res.excursion[f"{region}_joint"][b, k] == joint, (algo, k, region)
                np.testing.assert_allclose(res.excursion[f"{region}_excess"][b, k], excess, rtol=1e-9, atol=1e-12)
                np.testing.assert_allclose(res.excursion[f"{region}_time"][b, k], samples * res.dt, rtol=1e-12)
    # plain ILC leaves the hypercylinder on the way (transient growth); BEA only at its cuts
    worst = res.worst_excursion("cylinder")
    assert worst["excess"][2] > 0.1 and worst["time"][2] > 10 * res.dt
    assert worst["time"][0] <= res.dt * 1.000001


@pytest.mark.slow
def test_scale_to_rho_builds_estimates_of_the_target_rho():
    factors = np.array([[1.0, 1.0, 0.6], [1.4, 0.8, 1.1]])
    est, rho, reached = scale_to_rho(ROBOT, 0.9282, mass_scale=factors, inertia_scale=factors)
    assert reached.all()
    np.testing.assert_allclose(rho, 0.9282, atol=2e-4)
    for b in range(2):  # the refined maximum of jilc.contraction_factor agrees with the grid
        assert abs(jilc.contraction_factor(ROBOT, take_robot(est, b)) - 0.9282) < 2e-3
    # a common factor s gives rho = |1 - s| exactly
    np.testing.assert_allclose(rho_on_grid(ROBOT, with_link_errors(ROBOT, 1.5, 1.0, 1.5)), 0.5, rtol=1e-12)


def test_a_batch_of_robots_with_a_bad_run_names_it():
    robots, estimates = _variants()
    bad = estimates._replace(masses=estimates.masses * np.array([[1], [-1], [1]]))
    with pytest.raises(ValueError, match=r"estimate\[1\]\.masses\[0\]: must be > 0"):
        jilc.run_ilc(robots, bad, SET1, "bea", dt=DT)
    with pytest.raises(ValueError, match="disturbance_placement: unknown name"):
        jilc.run_ilc(ROBOT, jilc.paper_estimate(), SET1, "bea", dt=DT, disturbance_placement="sideways")
