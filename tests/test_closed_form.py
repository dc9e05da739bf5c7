"""The paper arm's closed form (model/closed_form.py) against the generic chain
(model/dynamics.py: Jacobians and the RNEA, itself checked against Pinocchio), and the
engine's choice between them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.model import _linalg as la
from jilc.model import closed_form as cf
from jilc.model import dynamics as dyn
from jilc.model.robot import PAPER_AXES, stack_robots
from tests.helpers import random_robot


def _rot_x(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def structured_robot(seed: int) -> jilc.Robot:
    """A random 3-joint arm of the paper's structure: its axes, gravity along z, links
    1-2 and the COMs of links 2-3 without x component, links 2-3 with inertias rotated
    about x only (no x-products); link 1 and every other number random."""
    rng = np.random.default_rng(1000 + seed)
    r = random_robot(seed, 3)
    links, coms, inertias = r.links.copy(), r.coms.copy(), r.inertias.copy()
    links[0:2, 0] = 0.0
    coms[1:3, 0] = 0.0
    for i in (1, 2):
        s = rng.uniform(0.002, 0.05, size=3)
        principal = r.masses[i] * np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
        R = _rot_x(rng.uniform(-np.pi, np.pi))
        inertias[i] = R @ np.diag(principal) @ R.T
        inertias[i, 0, 1:] = inertias[i, 1:, 0] = 0.0  # exactly zero, not rounding
    robot = r._replace(axes=np.array(PAPER_AXES), links=links, coms=coms, inertias=inertias,
                       gravity=np.array([0.0, 0.0, -rng.uniform(1.0, 12.0)]))
    jilc.validate_robot(robot)
    return robot


def _closed(robot, q, qd):
    k = cf.constants(robot)
    t = cf.arm_terms(k, la.sincos(q[..., 1]), la.sincos(q[..., 2]))
    A = jnp.stack([jnp.stack([jnp.broadcast_to(x, q.shape[:-1]) for x in row], -1)
                   for row in cf.mass_matrix_entries(t)], -2)
    n = jnp.stack(cf.bias_entries(t, [qd[..., i] for i in range(3)]), -1)
    return A, n


@pytest.mark.parametrize("seed", range(4))
def test_the_closed_form_is_the_generic_chains_inertia_and_bias_forces(seed):
    robot = structured_robot(seed)
    assert cf.mismatch(robot) is None
    rng = np.random.default_rng(seed)
    q, qd = jnp.asarray(rng.uniform(-4, 4, (64, 3))), jnp.asarray(rng.uniform(-6, 6, (64, 3)))
    A, n = _closed(robot, q, qd)
    no_friction = robot._replace(viscous=0.0 * robot.viscous, coulomb=0.0 * robot.coulomb)
    A_ref = dyn.mass_matrix(robot, q)
    n_ref = dyn.bias_forces(no_friction, q, qd)
    np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-14 * float(jnp.max(jnp.abs(A_ref))))
    np.testing.assert_allclose(n, n_ref, rtol=1e-11, atol=1e-12 * float(jnp.max(jnp.abs(n_ref))))


def test_batched_constants_are_the_runs_own():
    robots = [structured_robot(s) for s in range(3)]
    batch = stack_robots(robots)
    k = cf.constants(batch._replace(**{f: jnp.asarray(getattr(batch, f)) for f in batch._fields}))
    for b, robot in enumerate(robots):
        one = cf.constants(robot)
        for name in cf.CONSTANTS:
            assert float(jnp.broadcast_to(k[name], (3,))[b]) == pytest.approx(one[name], rel=1e-15, abs=1e-300)


def test_the_paper_models_have_the_structure_and_other_arms_are_named():
    for robot in (jilc.paper_robot(), jilc.paper_estimate(), *jilc.calibrated_model()[:2]):
        assert cf.mismatch(robot) is None
    assert cf.mismatch(stack_robots([structured_robot(0), structured_robot(1)])) is None
    r = structured_robot(0)
    bent = r._replace(coms=r.coms + np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert cf.mismatch(bent, "estimate") == "estimate.coms[1:3, 0]: the closed form needs zeros here, got [0.01, 0.0]"
    assert cf.mismatch(random_robot(0, 3)).startswith("robot.axes: ")
    assert cf.mismatch(random_robot(0, 4)).startswith("robot.masses: ")
    tilted = r._replace(gravity=np.array([0.5, 0.0, -9.81]))
    assert cf.mismatch(tilted).startswith("robot.gravity[0:2]: ")
    mixed = stack_robots([structured_robot(0), bent])  # one run without the structure
    assert cf.mismatch(mixed) is not None


def test_the_closed_form_takes_about_half_the_generic_arithmetic():
    """README: A, Ahat and the bias forces of the paper arm (sin/cos apart), counted in
    the optimized HLO of one tied evaluation over a batch."""
    import re

    robot, estimate = jilc.paper_robot(), jilc.paper_estimate()

    def generic(q, qd):
        q, qd = [q[i] for i in range(3)], [qd[i] for i in range(3)]
        trig = [la.sincos(x) for x in q]
        chain, chain_hat = dyn.chain_kinematics(robot, q, trig), dyn.chain_kinematics(estimate, q, trig)
        out = (dyn.mass_matrix_entries(robot, chain), dyn.mass_matrix_entries(estimate, chain_hat),
               dyn.rnea_entries(robot, chain, qd, None, gravity=True))
        return la.tie([x for x in jax.tree_util.tree_leaves(out) if not la.is_const(x)])

    def closed(q, qd):
        trig = [la.sincos(q[1]), la.sincos(q[2])]
        t, t_hat = cf.arm_terms(cf.constants(robot), *trig), cf.arm_terms(cf.constants(estimate), *trig)
        out = (cf.mass_matrix_entries(t), cf.mass_matrix_entries(t_hat), cf.bias_entries(t, [qd[i] for i in range(3)]))
        return la.tie([x for x in jax.tree_util.tree_leaves(out) if not la.is_const(x)])

    def trig_only(q, qd):
        return la.tie([la.sincos(q[1]), la.sincos(q[2])])

    def flops(f):
        text = jax.jit(f).lower(jnp.zeros((3, 1024)), jnp.zeros((3, 1024))).compile().as_text()
        return len(re.findall(r"= f64\[[\d,]*\]\S* (?:multiply|add|subtract|negate|divide)\(", text))

    base = flops(trig_only)
    g, c = flops(generic) - base, flops(closed) - base
    assert 180 <= g <= 250 and 70 <= c <= 120 and c < 0.55 * g, (g, c)
