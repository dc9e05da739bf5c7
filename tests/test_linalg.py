"""The small algebra of jilc._linalg: sin/cos, elementary rotations, Cramer's rule,
the frame of link 1 that the dynamics are computed in, and the fusion tie."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.model import _linalg as la


@pytest.mark.parametrize("bound", [4.0, 1e2, 1e4, 1e6, 1e8])
def test_sincos_matches_numpy_to_an_ulp(bound):
    x = np.random.default_rng(0).uniform(-bound, bound, 200_000)
    c, s = jax.jit(la.sincos)(x)
    assert c.dtype == jnp.float64
    # 1 ulp of 1: the reduced argument keeps full precision over the whole range
    assert np.max(np.abs(np.asarray(c) - np.cos(x))) <= 2.3e-16
    assert np.max(np.abs(np.asarray(s) - np.sin(x))) <= 2.3e-16


def test_sincos_special_values_and_quadrant_boundaries():
    x = np.array([0.0, np.pi / 4, np.pi / 2, np.pi, 1.5 * np.pi, -np.pi / 2, 1e-300, 2.5, -7.0])
    c, s = la.sincos(x)
    np.testing.assert_allclose(np.asarray(c), np.cos(x), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(np.asarray(s), np.sin(x), rtol=0, atol=2.3e-16)
    c, s = la.sincos(np.array([np.inf, -np.inf, np.nan]))
    assert np.all(np.isnan(np.asarray(c))) and np.all(np.isnan(np.asarray(s)))


def test_sincos_float32():
    x = np.random.default_rng(1).uniform(-10, 10, 10_000).astype(np.float32)
    c, s = la.sincos(jnp.asarray(x))
    assert c.dtype == jnp.float32 and s.dtype == jnp.float32
    ref = x.astype(np.float64)
    ulp = float(np.finfo(np.float32).eps)  # of 1; the polynomials run in float32 too
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(ref))) <= 5 * ulp
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(ref))) <= 5 * ulp


def test_log_is_numpys_to_an_ulp_for_positive_normal_floats():
    """la.log (the Box-Muller draws' logarithm): within 1 ulp of np.log over 600 decades,
    on the uniforms (h + 1) 2^-32 of the draws, and at powers of 2 and the sqrt(2) split."""
    rng = np.random.default_rng(3)
    x = np.concatenate([10.0 ** rng.uniform(-300, 300, 200_000),
                        (np.arange(1, 2 ** 32, 2 ** 32 // 300_007, dtype=np.float64)) * 2.0 ** -32,
                        [2.0 ** -32, 0.25, 0.5, 1.0, 2.0, 1.0 - 2.0 ** -32, np.sqrt(0.5), np.nextafter(np.sqrt(2.0), 2.0)]])
    ours = np.asarray(jax.jit(la.log)(jnp.asarray(x)))
    ref = np.log(x)
    assert ours.dtype == np.float64
    assert np.all(np.abs(ours - ref) <= np.spacing(np.abs(ref))), np.max(np.abs(ours - ref) / np.spacing(np.abs(ref)))
    assert ours[-5] == 0.0 and np.mean(ours == ref) > 0.9  # log 1 exactly; most values are np.log's own
    y = jnp.asarray(x[:1000].clip(1e-30, 1e30), jnp.float32)
    np.testing.assert_array_equal(np.asarray(la.log(y)), np.asarray(jnp.log(y)))  # float32: XLA's log


def test_sincos_of_time_is_sincos_for_a_scalar_and_xlas_for_an_array_with_exact_derivatives():
    t = np.random.default_rng(2).uniform(-20.0, 20.0, 10_000)
    one = jax.jit(jax.vmap(lambda x: la.sincos_of_time(x.reshape(()))))  # a scalar per call inside
    for got in (one(jnp.asarray(t)), jax.jit(la.sincos_of_time)(jnp.asarray(t))):
        np.testing.assert_allclose(np.asarray(got[0]), np.cos(t), rtol=0, atol=2.3e-16)
        np.testing.assert_allclose(np.asarray(got[1]), np.sin(t), rtol=0, atol=2.3e-16)
    scalar = jax.jit(la.sincos_of_time).lower(jnp.float64(1.0)).as_text()
    vector = jax.jit(la.sincos_of_time).lower(jnp.ones(32)).as_text()
    assert "sine" not in scalar and "cosine" not in scalar
    assert "sine" in vector and "cosine" in vector
    (c, s), (dc, ds) = jax.jvp(la.sincos_of_time, (jnp.asarray(t),), (jnp.ones_like(t),))
    np.testing.assert_allclose(np.asarray(c), np.cos(t), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(np.asarray(s), np.sin(t), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(np.asarray(dc), -np.sin(t), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(np.asarray(ds), np.cos(t), rtol=0, atol=2.3e-16)
    # second order (an output disturbance's eta''): -cos, -sin
    dd = jax.vmap(jax.grad(jax.grad(lambda x: la.sincos_of_time(x)[1])))(jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(dd), -np.sin(t), rtol=0, atol=4.5e-16)


@pytest.mark.parametrize("axis", [(0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_rodrigues_of_a_coordinate_axis_is_an_exact_elementary_rotation(axis):
    q = jnp.array([0.3, -2.0, 4.0])
    R = la.rodrigues(axis, jnp.cos(q), jnp.sin(q))
    k = [abs(a) for a in axis].index(1.0)
    assert R[k][k] == 1.0  # a constant, not c + (1 - c)
    for m in range(3):
        if m != k:
            assert R[k][m] == 0.0 and R[m][k] == 0.0
    # and the same matrix as the general formula, with axis as an array (no folding)
    Rg = la.rodrigues(tuple(jnp.asarray(a) for a in axis), jnp.cos(q), jnp.sin(q))
    np.testing.assert_allclose(la.stack_matrix(R), la.stack_matrix(Rg), atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_adjugate_solve_parts_solve_the_system(n):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(5, n, n))
    A = M @ np.swapaxes(M, 1, 2) + n * np.eye(n)
    b = rng.normal(size=(5, n))
    nested = [[A[:, i, j] for j in range(n)] for i in range(n)]
    num, r = la.adjugate_solve(nested, [b[:, i] for i in range(n)])
    x = np.stack([np.asarray(v * r) for v in num], axis=-1)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-12)
    with pytest.raises(ValueError, match="n must be 1, 2 or 3"):
        la.adjugate_solve([[1.0] * 4] * 4, [1.0] * 4)
    # the engine's form: adj(A) b and det A, divided per entry
    num, det = la.adjugate_parts(nested, [b[:, i] for i in range(n)])
    np.testing.assert_allclose(np.asarray(det), np.linalg.det(A), rtol=1e-12)
    x = np.stack([np.asarray(v / det) for v in num], axis=-1)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-12)


def test_paper_arm_dynamics_do_not_depend_on_the_first_joint_bitwise():
    """The first joint turns about gravity: in the frame of link 1, q_1 drops out of
    the computation, not just of the physics (the outputs are bitwise equal)."""
    robot = jilc.paper_robot(viscous=(0.1, 0.2, 0.05))
    rng = np.random.default_rng(2)
    q, qd, tau = rng.normal(size=(3, 50, 3))
    q_other = q.copy()
    q_other[:, 0] = rng.uniform(-10, 10, 50)
    for f, args, args_other in (
        (jilc.mass_matrix, (q,), (q_other,)),
        (jilc.bias_forces, (q, qd), (q_other, qd)),
        (jilc.forward_dynamics, (q, qd, tau), (q_other, qd, tau)),
    ):
        np.testing.assert_array_equal(np.asarray(f(robot, *args)), np.asarray(f(robot, *args_other)))


def test_gravity_off_the_first_axis_is_rotated_into_link_1():
    """A first joint that is not about gravity: its angle changes the gravity torques
    (checked against Pinocchio in test_pinocchio; here against the closed form of a
    single pendulum, tau = m g l_c sin q about a horizontal axis)."""
    robot = jilc.Robot(
        axes=np.array([[1.0, 0.0, 0.0]]), links=np.array([[0.0, 0.0, 1.0]]),
        masses=np.array([2.0]), coms=np.array([[0.0, 0.0, 0.5]]),
        inertias=np.zeros((1, 3, 3)), gravity=np.array([0.0, 0.0, -9.81]),
        viscous=np.zeros(1), coulomb=np.zeros(1),
    )
    q = np.linspace(-3, 3, 13)[:, None]
    np.testing.assert_allclose(np.asarray(jilc.gravity_forces(robot, q))[:, 0],
                               -2.0 * 9.81 * 0.5 * np.sin(q[:, 0]), atol=1e-13)


def test_tie_keeps_every_leaf_exactly():
    import jax.numpy as jnp

    tree = dict(a=jnp.array([-0.0, 1.5, np.inf, np.nan]), b=jnp.array([True, False, True, False]),
                c=jnp.array([3, -2, 0, 7], jnp.int32), d=2.0)
    out = la.tie(tree)
    assert out["d"] == 2.0
    np.testing.assert_array_equal(np.signbit(out["a"]), np.signbit(tree["a"]))
    for key in "abc":
        assert out[key].dtype == tree[key].dtype
        np.testing.assert_array_equal(out[key], tree[key])
