"""The paper's own formulation (2.1)-(2.2) as a check of the RNEA/Jacobian dynamics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jilc

RTOL = 1e-11  # relative to the largest entry of the reference
N_STATES = 20


def _states(n, seed, count=N_STATES):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, size=(count, n))
    qd = rng.normal(0.0, 2.0, size=(count, n))
    qdd = rng.normal(0.0, 5.0, size=(count, n))
    return q, qd, qdd


def _close(a, b, rtol=RTOL):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(a - b)) <= rtol * scale, np.max(np.abs(a - b)) / scale


@pytest.fixture(scope="module")
def robot():
    return jilc.paper_robot(viscous=(0.1, 0.2, 0.05), coulomb=(0.02, 0.01, 0.03))


@pytest.mark.slow
def test_christoffel_form_equals_rnea(robot):
    """sum A qdd + Gamma qd qd + g + friction == A qdd + bias_forces (eq. 2.1)."""
    q, qd, qdd = _states(3, 0)
    for i in range(N_STATES):
        A = jilc.mass_matrix(robot, q[i])
        gamma = jilc.christoffel_symbols(robot, q[i])
        velocity_terms = jnp.einsum("abc,a,b->c", gamma, qd[i], qd[i])
        friction = robot.viscous * qd[i] + robot.coulomb * np.sign(qd[i])
        lhs = A @ qdd[i] + velocity_terms + jilc.gravity_forces(robot, q[i]) + friction
        rhs = A @ qdd[i] + jilc.bias_forces(robot, q[i], qd[i])
        _close(lhs, rhs)
        _close(lhs, jilc.inverse_dynamics(robot, q[i], qd[i], qdd[i]))


def test_christoffel_symmetric_in_first_two_indices(robot):
    q, _, _ = _states(3, 1, count=3)
    for qi in q:
        gamma = np.asarray(jilc.christoffel_symbols(robot, qi))
        np.testing.assert_allclose(gamma, np.swapaxes(gamma, 0, 1), rtol=0, atol=1e-14)


@pytest.mark.slow
def test_Adot_minus_2C_is_skew(robot):
    q, qd, _ = _states(3, 2)
    for i in range(N_STATES):
        dA = jax.jacfwd(lambda x: jilc.mass_matrix(robot, x))(jnp.asarray(q[i]))
        Adot = dA @ qd[i]
        S = np.asarray(Adot - 2.0 * jilc.coriolis_matrix(robot, q[i], qd[i]))
        np.testing.assert_allclose(S, -S.T, rtol=0, atol=1e-12)
        # and C qd is the velocity part of the bias forces
        cq = jilc.coriolis_matrix(robot, q[i], qd[i]) @ qd[i]
        friction = robot.viscous * qd[i] + robot.coulomb * np.sign(qd[i])
        _close(cq, jilc.bias_forces(robot, q[i], qd[i]) - jilc.gravity_forces(robot, q[i]) - friction)


def test_mass_matrix_is_spd_and_forward_inverse_roundtrip(robot):
    q, qd, qdd = _states(3, 3, count=200)
    A = np.asarray(jilc.mass_matrix(robot, q))
    assert A.shape == (200, 3, 3)
    np.testing.assert_allclose(A, np.swapaxes(A, -1, -2), rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(A).min() > 0
    tau = jilc.inverse_dynamics(robot, q, qd, qdd)
    _close(jilc.forward_dynamics(robot, q, qd, tau), qdd, rtol=1e-9)


def test_broadcasting_matches_vmap_and_jit(robot):
    q, qd, _ = _states(3, 4, count=64)
    tau = np.ones((64, 3))
    batched = jilc.forward_dynamics(robot, q, qd, tau)
    mapped = jax.jit(jax.vmap(lambda a, b, c: jilc.forward_dynamics(robot, a, b, c)))(q, qd, tau)
    np.testing.assert_allclose(batched, mapped, rtol=1e-13, atol=1e-13)
    # a batch of robots via vmap over the pytree
    robots = jax.tree_util.tree_map(lambda x: np.stack([x, x]), robot)
    two = jax.vmap(jilc.forward_dynamics, in_axes=(0, None, None, None))(robots, q[0], qd[0], tau[0])
    np.testing.assert_allclose(two[0], batched[0], rtol=1e-13)
    np.testing.assert_allclose(two[1], batched[0], rtol=1e-13)


def test_gravity_does_no_work_when_horizontal_axis_is_vertical_chain():
    """Hand check: link 1 spins about the gravity axis, so g_1(q) == 0 for any q."""
    robot = jilc.paper_robot()
    q, _, _ = _states(3, 5, count=50)
    g = np.asarray(jilc.gravity_forces(robot, q))
    np.testing.assert_allclose(g[:, 0], 0.0, atol=1e-14)
    # joint 3 at q2 = q3 = 0: link 3 points along +y, lever 0.175 m, axis -x
    g0 = np.asarray(jilc.gravity_forces(robot, np.zeros(3)))
    np.testing.assert_allclose(g0[2], -0.35 * 9.81 * 0.175, rtol=1e-13)


# The paper's arm (Table 1) and its estimate, written out by hand from the solid-
# cylinder formulas of docs/model.md section 2 (r = 0.02 m, centre of mass at mid-link):
# axial m r^2 / 2, transverse m (3 r^2 + l^2) / 12. Links 1 and 2 lie along z, link 3
# along y. Pinocchio, the NumPy reference and the engine all receive these arrays
# from jilc.cylinder_inertia, so only a hand-written copy checks the helper itself.
#   link 1: m = 0.15, l = 0.15: axial 0.15 * 4e-4 / 2 = 3e-5,
#           transverse 0.15 * (1.2e-3 + 0.0225) / 12 = 0.003555 / 12 = 2.9625e-4
#   link 2: m = 0.5, l = 0.5: axial 1e-4, transverse 0.5 * 0.2512 / 12 = 0.1256 / 12
#   link 3: m = 0.35, l = 0.35: axial 7e-5, transverse 0.35 * 0.1237 / 12 = 0.043295 / 12
# The estimate scales every mass, so every inertia, by s = 1.9282:
#   masses 0.28923, 0.9641, 0.67487; link 1: 5.7846e-5, 5.7122925e-4;
#   link 2: 1.9282e-4, 0.24218192 / 12; link 3: 1.34974e-4, 0.083481419 / 12.
PAPER_LINKS = [[0.0, 0.0, 0.15], [0.0, 0.0, 0.5], [0.0, 0.35, 0.0]]
PAPER_COMS = [[0.0, 0.0, 0.075], [0.0, 0.0, 0.25], [0.0, 0.175, 0.0]]
PAPER_MASSES = [0.15, 0.5, 0.35]
PAPER_INERTIAS = [
    np.diag([2.9625e-4, 2.9625e-4, 3e-5]),
    np.diag([0.1256 / 12, 0.1256 / 12, 1e-4]),
    np.diag([0.043295 / 12, 7e-5, 0.043295 / 12]),
]
ESTIMATE_MASSES = [0.28923, 0.9641, 0.67487]
ESTIMATE_INERTIAS = [
    np.diag([5.7122925e-4, 5.7122925e-4, 5.7846e-5]),
    np.diag([0.24218192 / 12, 0.24218192 / 12, 1.9282e-4]),
    np.diag([0.083481419 / 12, 1.34974e-4, 0.083481419 / 12]),
]
PARAMETER_RTOL = 1e-12  # decimal literals vs the helper's arithmetic: a few ulps


@pytest.mark.parametrize("which", ["robot", "estimate"])
def test_paper_arm_parameters_equal_the_hand_computed_cylinders(which):
    if which == "robot":
        arm, masses, inertias = jilc.paper_robot(), PAPER_MASSES, PAPER_INERTIAS
    else:
        arm, masses, inertias = jilc.paper_estimate(), ESTIMATE_MASSES, ESTIMATE_INERTIAS
    np.testing.assert_array_equal(arm.axes, [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(arm.links, PAPER_LINKS)
    np.testing.assert_allclose(arm.coms, PAPER_COMS, rtol=PARAMETER_RTOL, atol=0)
    np.testing.assert_allclose(arm.masses, masses, rtol=PARAMETER_RTOL, atol=0)
    assert arm.inertias.shape == (3, 3, 3)
    for i in range(3):
        got = np.asarray(arm.inertias[i])
        np.testing.assert_allclose(np.diag(got), np.diag(inertias[i]), rtol=PARAMETER_RTOL, atol=0,
                                   err_msg=f"link {i + 1}")
        # off-diagonal entries exactly zero: the links lie along coordinate axes
        np.testing.assert_array_equal(got - np.diag(np.diag(got)), 0.0, err_msg=f"link {i + 1}")
    np.testing.assert_array_equal(arm.gravity, [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(arm.viscous, 0.0)
    np.testing.assert_array_equal(arm.coulomb, 0.0)
