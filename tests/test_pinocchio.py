"""Independent check of jilc's rigid-body dynamics against Pinocchio.

The same revolute chain (docs/model.md section 1) is built in Pinocchio from a ``jilc.Robot``
and every public dynamics function is compared, on a batch of random states, with
Pinocchio's CRBA / RNEA / ABA. Pinocchio has no joint friction, so the friction
torque viscous*qd + coulomb*sign(qd) is added to its RNEA results and subtracted
from tau before its ABA.

Run with ``pytest -s`` to see the observed maximum relative differences.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

import jilc
from tests.helpers import friction_torque, pinocchio_model, random_robot

pin = pytest.importorskip("pinocchio")

# Tolerance of every comparison. For each state s the error is
#     max_k |ours[s, k] - ref[s, k]| / max(1, max_k |ref[s, k]|)
# (k runs over the n or n*n entries: relative to the largest reference entry of that
# state, absolute when the reference is smaller than 1), and the test asserts that
# the maximum of this error over all states is <= RTOL.
RTOL = 1e-10
# jit(vmap(forward_dynamics)) against the batched eager call, same error measure.
JIT_RTOL = 1e-13

N_STATES = 200
QUANTITIES = (
    "mass_matrix",
    "bias_forces",
    "gravity_forces",
    "inverse_dynamics",
    "forward_dynamics",
)

# (robot id, quantity) -> max relative difference observed; printed at the end.
MAX_REL_DIFF: dict = {}


# --------------------------------------------------------------------------- helpers

ROBOTS = {
    "paper": lambda: jilc.paper_robot(),
    "rand_n2_s0": lambda: random_robot(0, 2),
    "rand_n3_s1": lambda: random_robot(1, 3),
    "rand_n4_s2": lambda: random_robot(2, 4),
    "rand_n5_s3": lambda: random_robot(3, 5),
    "rand_n6_s4": lambda: random_robot(4, 6),
    "rand_n6_s5": lambda: random_robot(5, 6),
}


def random_states(seed: int, n: int, count: int = N_STATES):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, size=(count, n))
    qd = rng.normal(0.0, 2.0, size=(count, n))
    qdd = rng.normal(0.0, 5.0, size=(count, n))
    tau = rng.normal(0.0, 2.0, size=(count, n))
    return q, qd, qdd, tau


def rel_diff(ours, ref) -> float:
    """Max over states of max|ours - ref| / max(1, max|ref|) (per state)."""
    ours = np.asarray(ours).reshape(len(ref), -1)
    ref = np.asarray(ref).reshape(len(ref), -1)
    scale = np.maximum(1.0, np.max(np.abs(ref), axis=1))
    return float(np.max(np.max(np.abs(ours - ref), axis=1) / scale))


def pinocchio_reference(robot: jilc.Robot, q, qd, qdd, tau) -> dict:
    """All five quantities from Pinocchio, one state at a time."""
    model = pinocchio_model(robot)
    data = model.createData()
    out = {k: [] for k in QUANTITIES}
    for s in range(len(q)):
        fr = friction_torque(robot, qd[s])
        M = pin.crba(model, data, q[s]).copy()
        out["mass_matrix"].append(np.triu(M) + np.triu(M, 1).T)
        out["bias_forces"].append(pin.nonLinearEffects(model, data, q[s], qd[s]) + fr)
        out["gravity_forces"].append(pin.computeGeneralizedGravity(model, data, q[s]).copy())
        out["inverse_dynamics"].append(pin.rnea(model, data, q[s], qd[s], qdd[s]) + fr)
        out["forward_dynamics"].append(pin.aba(model, data, q[s], qd[s], tau[s] - fr).copy())
    return {k: np.stack(v) for k, v in out.items()}


@functools.lru_cache(maxsize=None)
def case(name: str):
    """Robot, states, jilc's batched results (one call each) and Pinocchio's."""
    robot = ROBOTS[name]()
    seed = 1000 + list(ROBOTS).index(name)
    q, qd, qdd, tau = random_states(seed, robot.n)
    ours = {
        "mass_matrix": jilc.mass_matrix(robot, q),
        "bias_forces": jilc.bias_forces(robot, q, qd),
        "gravity_forces": jilc.gravity_forces(robot, q),
        "inverse_dynamics": jilc.inverse_dynamics(robot, q, qd, qdd),
        "forward_dynamics": jilc.forward_dynamics(robot, q, qd, tau),
    }
    ours = {k: np.asarray(v) for k, v in ours.items()}
    ref = pinocchio_reference(robot, q, qd, qdd, tau)
    return robot, (q, qd, qdd, tau), ours, ref


# ----------------------------------------------------------------------------- tests


@pytest.mark.parametrize("name", list(ROBOTS))
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_matches_pinocchio(name, quantity):
    robot, _, ours, ref = case(name)
    n = robot.n
    expected_shape = (N_STATES, n, n) if quantity == "mass_matrix" else (N_STATES, n)
    assert ours[quantity].shape == expected_shape
    assert ours[quantity].dtype == np.float64
    assert np.all(np.isfinite(ref[quantity]))
    err = rel_diff(ours[quantity], ref[quantity])
    MAX_REL_DIFF[(name, quantity)] = err
    print(f"\n[pinocchio] {name:<11} n={n} {quantity:<16} max rel diff {err:.3e}", end="")
    assert err <= RTOL, f"{name}: {quantity} differs from Pinocchio by {err:.3e} > {RTOL}"


# Small chains only: XLA's compile time of the unrolled n-joint graph grows steeply
# with n (about 2 s at n = 3 but about 20 s at n = 6 on a 2-core CPU).
@pytest.mark.parametrize("name", ["paper", "rand_n2_s0"])
def test_jit_vmap_forward_dynamics_matches_batched(name):
    robot, (q, qd, _, tau), ours, _ = case(name)
    fd = jax.jit(jax.vmap(jilc.forward_dynamics, in_axes=(None, 0, 0, 0)))
    got = np.asarray(fd(robot, q, qd, tau))
    err = rel_diff(got, ours["forward_dynamics"])
    print(f"\n[jit/vmap]  {name:<11} forward_dynamics vs batched: {err:.3e}", end="")
    assert err <= JIT_RTOL


def test_comparison_detects_a_small_model_error():
    """The check is sharp: a 1e-6 relative mass error in one link is far above RTOL."""
    robot, (q, qd, qdd, tau), ours, _ = case("rand_n4_s2")
    wrong = robot._replace(masses=robot.masses * np.array([1.0, 1.0, 1.0 + 1e-6, 1.0]))
    ref = pinocchio_reference(wrong, q[:20], qd[:20], qdd[:20], tau[:20])
    for quantity in ("mass_matrix", "inverse_dynamics", "forward_dynamics"):
        assert rel_diff(ours[quantity][:20], ref[quantity]) > 100 * RTOL, quantity


@pytest.fixture(scope="module", autouse=True)
def _print_summary():
    """After the module: one line per quantity, the worst max relative difference."""
    yield
    print()
    for quantity in QUANTITIES:
        errs = {name: e for (name, q), e in MAX_REL_DIFF.items() if q == quantity}
        if errs:
            worst = max(errs, key=errs.get)
            print(
                f"[pinocchio summary] {quantity:<16} worst {errs[worst]:.3e} ({worst}), "
                f"over {len(errs)} robots, RTOL {RTOL:g}"
            )
