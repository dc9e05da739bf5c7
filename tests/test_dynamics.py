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
