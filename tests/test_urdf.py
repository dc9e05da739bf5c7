"""URDF chains (docs/model.md#urdf-chains-frame-conventions): jilc's dynamics of a chain read
from a URDF against Pinocchio's of the same file (UR5, Panda, the paper arm, a chain with
rotated frames and merged links), the paper arm's URDF against paper_robot(), the
estimate of a URDF robot, and the one-line error of every structure jilc does not model.

Run with ``pytest -s`` to see the observed maximum relative differences.
"""

from __future__ import annotations

import functools
import importlib.metadata
import textwrap

import numpy as np
import pytest

import jilc
from jilc.model.urdf import PAPER_ARM_URDF, example_robot_urdf, load_chain, write_urdf
from tests.helpers import random_robot

# Every comparison with Pinocchio: for each state s,
#     max_k |ours[s, k] - ref[s, k]| / max_k |ref[s, k]|
# (relative to the largest entry of that state's reference), at most RTOL over all states.
RTOL = 1e-10
N_STATES = 100


def _has_example_robots() -> bool:
    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


needs_example_robots = pytest.mark.skipif(not _has_example_robots(),
                                          reason="example-robot-data is not installed (pip install -e '.[robots]')")


# A chain whose frames are not aligned with the base: a fixed mount with a rotation,
# rotated joint origins, a rotated inertial, a massive link fixed to a moving link on
# the path (l1b, merged into l1) and one off the path (camera, merged into l1), a
# continuous joint about a skew axis, and a tool below the last joint.
TRICKY = """\
<robot name="tricky">
  <link name="world"/>
  <link name="mount"><inertial><mass value="3.0"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="mount_joint" type="fixed">
    <parent link="world"/><child link="mount"/><origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.7"/>
  </joint>
  <link name="l1"><inertial><origin xyz="0.02 0.01 0.2" rpy="0.1 0.2 0.3"/><mass value="1.5"/>
    <inertia ixx="0.03" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.003" izz="0.01"/></inertial></link>
  <joint name="j1" type="revolute">
    <parent link="mount"/><child link="l1"/><origin xyz="0 0 0.1" rpy="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <link name="l1b"><inertial><origin xyz="0 0.05 0" rpy="0.5 0 0"/><mass value="0.4"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/></inertial></link>
  <joint name="l1_l1b" type="fixed">
    <parent link="l1"/><child link="l1b"/><origin xyz="0 0 0.4" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="camera"><inertial><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="camera_joint" type="fixed">
    <parent link="l1"/><child link="camera"/><origin xyz="0.05 0 0.1" rpy="0 0.3 0"/>
  </joint>
  <link name="l2"><inertial><origin xyz="0.1 0.05 -0.02"/><mass value="0.9"/>
    <inertia ixx="0.01" ixy="0.0005" ixz="0" iyy="0.012" iyz="0" izz="0.006"/></inertial></link>
  <joint name="j2" type="continuous">
    <parent link="l1b"/><child link="l2"/><origin xyz="0.02 0 0.05" rpy="0 -0.6 0.2"/>
    <axis xyz="0 0.6 0.8"/><dynamics damping="0.25" friction="0.1"/>
  </joint>
  <link name="l3"><inertial><origin xyz="0 0 0.1" rpy="0 0 1"/><mass value="0.6"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.002"/></inertial></link>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0" rpy="0.2 0.1 -0.3"/><axis xyz="1 0 0"/>
    <limit effort="10" velocity="1"/>
  </joint>
  <link name="tool"><inertial><origin xyz="0 0 0.03"/><mass value="0.3"/>
    <inertia ixx="3e-4" ixy="0" ixz="0" iyy="3e-4" iyz="0" izz="2e-4"/></inertial></link>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/><child link="tool"/><origin xyz="0 0 0.2" rpy="0 0 0.5"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def tricky_urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "tricky.urdf"
    path.write_text(TRICKY)
    return path


# ------------------------------------------------------------------- against Pinocchio


def _pinocchio_reference(path, chain, q, qd, tau):
    """Pinocchio's A(q), n(q, qd) (RNEA at qdd = 0, gravity included, no friction) and ABA
    of the URDF at ``path``, joints other than the chain's locked at their neutral (zero)
    position; chain states mapped to Pinocchio's (cos, sin) for continuous joints."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(name) for name in model.names[1:] if name not in chain.joints]
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    model.gravity.linear = np.asarray(chain.robot.gravity, dtype=np.float64)
    data = model.createData()
    joints = [model.joints[model.getJointId(name)] for name in chain.joints]
    assert model.nv == chain.robot.n
    P = np.zeros((model.nv, model.nv))  # chain order -> Pinocchio's velocity order
    for k, j in enumerate(joints):
        P[k, j.idx_v] = 1.0
    M, bias, qdd = [], [], []
    for s in range(len(q)):
        x = pin.neutral(model)
        for k, j in enumerate(joints):
            if j.nq == 2:  # continuous: (cos, sin)
                x[j.idx_q:j.idx_q + 2] = np.cos(q[s, k]), np.sin(q[s, k])
            else:
                x[j.idx_q] = q[s, k]
        v = P.T @ qd[s]
        A = pin.crba(model, data, x)
        A = np.triu(A) + np.triu(A, 1).T
        M.append(P @ A @ P.T)
        bias.append(P @ pin.rnea(model, data, x, v, np.zeros(model.nv)))
        qdd.append(P @ pin.aba(model, data, x, v, P.T @ tau[s]))
    return np.stack(M), np.stack(bias), np.stack(qdd)


def _rel(ours, ref) -> float:
    ours = np.asarray(ours).reshape(len(ref), -1)
    ref = np.asarray(ref).reshape(len(ref), -1)
    return float(np.max(np.max(np.abs(ours - ref), axis=1) / np.max(np.abs(ref), axis=1)))


CASES = {
    "ur5": lambda: (example_robot_urdf("ur5"), None),
    "panda": lambda: (example_robot_urdf("panda"), "panda_link8"),
    "paper_arm": lambda: (PAPER_ARM_URDF, None),
}


@functools.lru_cache(maxsize=None)
def _compare(name, path, tip):
    chain = load_chain(path, tip=tip)
    n = chain.robot.n
    rng = np.random.default_rng(7 + n)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, n))
    qd = rng.normal(0.0, 2.0, (N_STATES, n))
    tau = rng.normal(0.0, 5.0, (N_STATES, n))
    M, bias, qdd = _pinocchio_reference(path, chain, q, qd, tau)
    friction = chain.robot.viscous * qd + chain.robot.coulomb * np.sign(qd)  # Pinocchio has none
    errors = {
        "mass_matrix": _rel(jilc.mass_matrix(chain.robot, q), M),
        "bias_forces": _rel(jilc.bias_forces(chain.robot, q, qd), bias + friction),
        "forward_dynamics": _rel(jilc.forward_dynamics(chain.robot, q, qd, tau + friction), qdd),
    }
    for quantity, err in errors.items():
        print(f"\n[urdf vs pinocchio] {name:<10} n={n} {quantity:<16} max rel diff {err:.3e}", end="")
    return chain, errors


@pytest.mark.parametrize("name", list(CASES))
def test_dynamics_match_pinocchio_on_the_same_urdf(name):
    if name != "paper_arm" and not _has_example_robots():
        pytest.skip("example-robot-data is not installed (pip install -e '.[robots]')")
    path, tip = CASES[name]()
    chain, errors = _compare(name, path, tip)
    assert chain.robot.n == {"ur5": 6, "panda": 7, "paper_arm": 3}[name]
    for quantity, err in errors.items():
        assert err <= RTOL, f"{name}: {quantity} differs from Pinocchio by {err:.3e} > {RTOL}"


def test_rotated_frames_and_merged_links_match_pinocchio(tricky_urdf):
    chain, errors = _compare("tricky", tricky_urdf, "tool")
    assert chain.joints == ("j1", "j2", "j3") and chain.links == ("l1", "l2", "l3")
    assert chain.robot.masses.tolist() == pytest.approx([1.5 + 0.4 + 0.2, 0.9, 0.6 + 0.3], abs=1e-15)
    assert chain.robot.viscous.tolist() == [0.0, 0.25, 0.0] and chain.robot.coulomb.tolist() == [0.0, 0.1, 0.0]
    assert chain.lower is None and chain.upper is None  # j2 is continuous, j3's <limit> has no lower/upper
    for quantity, err in errors.items():
        assert err <= RTOL, f"tricky: {quantity} differs from Pinocchio by {err:.3e} > {RTOL}"


def test_the_comparison_is_sharp(tricky_urdf):
    """A 1e-6 relative error in one link's mass is far above RTOL."""
    chain, _ = _compare("tricky", tricky_urdf, "tool")
    wrong = chain.robot._replace(masses=chain.robot.masses * np.array([1.0, 1.0 + 1e-6, 1.0]))
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (10, 3))
    M, _, _ = _pinocchio_reference(tricky_urdf, chain, q, q, q)
    assert _rel(jilc.mass_matrix(wrong, q), M) > 100 * RTOL


# ------------------------------------------------------------------------ conversion


def test_paper_arm_urdf_is_the_paper_robot_field_by_field():
    chain = load_chain(PAPER_ARM_URDF)
    expected = jilc.paper_robot()
    for field in jilc.Robot._fields:
        np.testing.assert_array_equal(getattr(chain.robot, field), getattr(expected, field), err_msg=field)
    assert chain.joints == ("joint1", "joint2", "joint3") and chain.links == ("link1", "link2", "link3")
    assert chain.lower is None and chain.upper is None  # continuous joints: the engine's CO box applies


def test_the_packaged_paper_arm_urdf_is_what_write_urdf_writes(tmp_path):
    fresh = load_chain(write_urdf(jilc.paper_robot(), tmp_path / "paper_arm.urdf", name="paper_arm"))
    packaged = load_chain(PAPER_ARM_URDF)
    assert fresh.joints == packaged.joints and fresh.links == packaged.links
    for field in jilc.Robot._fields:
        np.testing.assert_array_equal(getattr(fresh.robot, field), getattr(packaged.robot, field), err_msg=field)


def test_write_urdf_round_trip_with_limits_and_friction(tmp_path):
    robot = random_robot(3, 5)
    lower, upper = -np.arange(1.0, 6.0), np.arange(1.0, 6.0) / 2
    chain = load_chain(write_urdf(robot, tmp_path / "r.urdf", lower=lower, upper=upper))
    for field in jilc.Robot._fields:
        np.testing.assert_allclose(getattr(chain.robot, field), getattr(robot, field), rtol=0, atol=1e-15,
                                   err_msg=field)
    np.testing.assert_array_equal(chain.lower, lower)
    np.testing.assert_array_equal(chain.upper, upper)


@needs_example_robots
def test_ur5_chain_limits_and_default_tip():
    chain = load_chain(example_robot_urdf("ur5"))
    assert chain.joints == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                            "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    # the default tip: wrist_3_link, where the fixed frames ee_link and tool0 branch off
    assert chain.links[-1] == "wrist_3_link" and chain.robot.links[-1].tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_array_equal(chain.lower, [-6.28318530718] * 2 + [-3.14159265359] + [-6.28318530718] * 3)
    np.testing.assert_array_equal(chain.upper, -chain.lower)
    # a tip below the last joint moves the end point, not the dynamics
    ee = load_chain(example_robot_urdf("ur5"), tip="ee_link")
    np.testing.assert_allclose(ee.robot.links[-1], [0.0, 0.0823, 0.0], atol=1e-15)
    for field in ("axes", "masses", "coms", "inertias"):
        np.testing.assert_array_equal(getattr(ee.robot, field), getattr(chain.robot, field))


@needs_example_robots
def test_panda_hand_and_fingers_move_with_the_last_joint():
    arm = load_chain(example_robot_urdf("panda"), tip="panda_link8")
    tcp = load_chain(example_robot_urdf("panda"), tip="panda_hand_tcp")
    assert arm.joints == tcp.joints == tuple(f"panda_joint{i}" for i in range(1, 8))
    # link 7 + hand + two fingers (locked at 0)
    assert arm.robot.masses[-1] == pytest.approx(0.735522 + 0.73 + 2 * 0.015, abs=1e-14)
    np.testing.assert_allclose(arm.robot.viscous, 0.003)  # <dynamics damping>
    np.testing.assert_allclose(tcp.robot.links[-1], [0.0, 0.0, -(0.107 + 0.1034)], atol=1e-15)
    for field in ("axes", "masses", "coms", "inertias", "viscous"):
        np.testing.assert_array_equal(getattr(tcp.robot, field), getattr(arm.robot, field))
    assert arm.lower[3] == -3.0718 and arm.upper[5] == 3.7525


def test_gravity_and_base_below_the_root(tricky_urdf):
    chain = load_chain(tricky_urdf, base="mount", tip="l3", gravity=(0.0, -9.81, 0.0))
    assert chain.robot.gravity.tolist() == [0.0, -9.81, 0.0]
    assert chain.robot.axes[0].tolist() == pytest.approx([0.0, 0.0, 1.0], abs=1e-15)  # mount's frame
    assert jilc.robot_from_urdf(tricky_urdf, base="l1", tip="l3").n == 2


@needs_example_robots
def test_the_estimate_of_a_urdf_robot_has_per_link_errors():
    """The estimate of a URDF robot is the same URDF with link errors (jilc.with_link_errors)."""
    robot = jilc.robot_from_urdf(example_robot_urdf("panda"), tip="panda_link8")
    mass = np.linspace(0.8, 1.4, 7)
    com = np.linspace(1.1, 0.9, 7)
    inertia = np.linspace(1.2, 0.7, 7)
    estimate = jilc.with_link_errors(robot, mass_scale=mass, com_scale=com, inertia_scale=inertia)
    jilc.validate_robot(estimate, name="estimate")
    np.testing.assert_array_equal(estimate.masses, robot.masses * mass)
    np.testing.assert_array_equal(estimate.coms, robot.coms * com[:, None])
    np.testing.assert_array_equal(estimate.inertias, robot.inertias * inertia[:, None, None])
    for field in ("axes", "links", "gravity", "viscous", "coulomb"):
        np.testing.assert_array_equal(getattr(estimate, field), getattr(robot, field))
    # a common mass and inertia factor s scales A(q) by s: Ahat A^-1 = s I
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, (4, 7))
    scaled = jilc.with_link_errors(robot, mass_scale=1.5, inertia_scale=1.5)
    np.testing.assert_allclose(jilc.mass_matrix(scaled, q), 1.5 * np.asarray(jilc.mass_matrix(robot, q)),
                               rtol=1e-13, atol=1e-15)
    # a batch of estimates (model variants), one per row of factors
    batch = jilc.with_link_errors(robot, mass_scale=np.stack([mass, 1 / mass]))
    assert batch.masses.shape == (2, 7)
    jilc.validate_robot(batch)


# -------------------------------------------------------------------- what is refused


def _urdf(tmp_path, body: str):
    path = tmp_path / "bad.urdf"
    path.write_text(f'<robot name="bad">\n{textwrap.dedent(body)}\n</robot>\n')
    return path


def _link(name, mass=1.0):
    return (f'<link name="{name}"><inertial><origin xyz="0 0 0.1"/><mass value="{mass}"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')


def _joint(name, parent, child, type="revolute", axis='<axis xyz="0 1 0"/>', extra=""):
    return (f'<joint name="{name}" type="{type}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.2"/>{axis}{extra}</joint>')


BASE = '<link name="base"/>'
TWO = "\n".join([BASE, _link("l1"), _link("l2"), _joint("j1", "base", "l1"), _joint("j2", "l1", "l2")])

BAD = {
    "prismatic": (
        [BASE, _link("l1"), _link("l2"), _joint("j1", "base", "l1"), _joint("j2", "l1", "l2", type="prismatic")],
        {}, "bad.urdf: joint j2 is prismatic: only revolute, continuous and fixed joints can be in the chain"),
    "floating": (
        [BASE, _link("l1"), _joint("j1", "base", "l1", type="floating")],
        {}, "bad.urdf: joint j1 is floating: only revolute, continuous and fixed joints can be in the chain"),
    "continuous_without_axis": (
        [BASE, _link("l1"), _link("l2"), _joint("j1", "base", "l1"), _joint("j2", "l1", "l2", "continuous", "")],
        {}, "bad.urdf: joint j2 (continuous) has no <axis>: give it explicitly (the URDF default (1, 0, 0) "
            "is not assumed)"),
    "revolute_without_axis": (
        [BASE, _link("l1"), _joint("j1", "base", "l1", axis="")],
        {}, "bad.urdf: joint j1 (revolute) has no <axis>: give it explicitly (the URDF default (1, 0, 0) "
            "is not assumed)"),
    "zero_axis": (
        [BASE, _link("l1"), _joint("j1", "base", "l1", axis='<axis xyz="0 0 0"/>')],
        {}, "bad.urdf: joint j1: the axis [0.0, 0.0, 0.0] is not a direction"),
    "mimic": (
        [BASE, _link("l1"), _link("l2"), _joint("j1", "base", "l1"),
         _joint("j2", "l1", "l2", extra='<mimic joint="j1"/>')],
        {}, "bad.urdf: joint j2 mimics joint j1: coupled joints are not supported"),
    "branch_without_tip": (
        [BASE, _link("l1"), _link("a"), _link("b"), _joint("j1", "base", "l1"), _joint("ja", "l1", "a"),
         _joint("jb", "l1", "b")],
        {}, "bad.urdf: link l1 branches into joints ja, jb that move: give the chain's tip="),
    "branch_between_base_and_tip": (
        [BASE, _link("l1"), _link("a"), _link("b"), _joint("j1", "base", "l1"), _joint("ja", "l1", "a"),
         _joint("jb", "l1", "b")],
        {"tip": "a"}, "bad.urdf: link l1 branches off the chain at joint jb (revolute) between base and tip; "
                      "only fixed joints may branch off a link that a later joint of the chain moves"),
    "closed_loop": (
        [BASE, _link("l1"), _link("l2"), _joint("j1", "base", "l1"), _joint("j2", "l1", "l2"),
         _joint("j3", "base", "l2")],
        {}, "bad.urdf: closed loop: link l2 is the child of joints j2 and j3 (a URDF must be a tree)"),
    "closed_loop_without_root": (
        [_link("l1"), _link("l2"), _joint("j1", "l2", "l1"), _joint("j2", "l1", "l2")],
        {}, "bad.urdf: closed loop: every link is a joint's child, so there is no root link"),
    "missing_inertial": (
        [BASE, _link("l1"), '<link name="l2"/>', '<link name="frame"/>', _joint("j1", "base", "l1"),
         _joint("j2", "l1", "l2"), _joint("f", "l2", "frame", type="fixed", axis="")],
        {}, "bad.urdf: link l2 (moved by joint j2) has no mass: no <inertial> with mass > 0 on it or on a link "
            "fixed to it"),
    "zero_mass": (
        [BASE, _link("l1", mass=0.0), _joint("j1", "base", "l1")],
        {}, "bad.urdf: link l1 (moved by joint j1) has no mass: no <inertial> with mass > 0 on it or on a link "
            "fixed to it"),
    "negative_mass": (
        [BASE, _link("l1", mass=-1.0), _joint("j1", "base", "l1")],
        {}, "bad.urdf: link l1: mass must be finite and >= 0, got -1.0"),
    "inertial_without_mass": (
        [BASE, '<link name="l1"><inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
         '</link>', _joint("j1", "base", "l1")],
        {}, "bad.urdf: link l1: <inertial> has no <mass>"),
    "point_mass": (
        [BASE, '<link name="l1"><inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
         'izz="0"/></inertial></link>', _joint("j1", "base", "l1")],
        {}, "bad.urdf: link l1 (moved by joint j1): its inertia about the centre of mass is not positive definite "
            "(eigenvalues [0.0, 0.0, 0.0])"),
    "unknown_tip": ([TWO], {"tip": "hand"}, "bad.urdf: tip link 'hand' is not in the URDF"),
    "unknown_base": ([TWO], {"base": "world"}, "bad.urdf: base link 'world' is not in the URDF"),
    "tip_not_below_base": ([TWO], {"base": "l2", "tip": "l1"}, "bad.urdf: tip link l1 is not below base link l2"),
    "no_revolute_joint": ([TWO], {"base": "l2", "tip": "l2"},
                          "bad.urdf: no revolute or continuous joint between base l2 and tip l2"),
    "undefined_link": ([BASE, _link("l1"), _joint("j1", "base", "l9")],
                       {}, "bad.urdf: joint j1: its child link 'l9' is not defined"),
    "several_roots": ([BASE, '<link name="other"/>', _link("l1"), _joint("j1", "base", "l1")],
                      {}, "bad.urdf: several root links (base, other): give base="),
    "bad_limits": ([BASE, _link("l1"), _joint("j1", "base", "l1", extra='<limit lower="1" upper="-1" '
                                                                     'effort="1" velocity="1"/>')],
                   {}, "bad.urdf: joint j1: limit lower 1.0 is not below upper -1.0"),
    "negative_damping": ([BASE, _link("l1"), _joint("j1", "base", "l1", extra='<dynamics damping="-0.5"/>')],
                         {}, "bad.urdf: joint j1: <dynamics> damping and friction must be >= 0"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_unsupported_structures_get_a_one_line_error(tmp_path, case):
    parts, kwargs, message = BAD[case]
    path = _urdf(tmp_path, "\n".join(parts))
    with pytest.raises(ValueError) as info:
        load_chain(path, **kwargs)
    assert str(info.value) == message
    assert "\n" not in str(info.value)


def test_a_file_that_is_not_a_urdf_gets_a_one_line_error(tmp_path):
    with pytest.raises(ValueError, match=r"^urdf: no such file: .*missing\.urdf$"):
        load_chain(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match=r"^broken\.urdf: not well-formed XML: ") as info:
        load_chain(broken)
    assert "\n" not in str(info.value)
    other = tmp_path / "other.urdf"
    other.write_text("<sdf/>")
    with pytest.raises(ValueError, match=r"^other\.urdf: the root element is <sdf>, not <robot>$"):
        load_chain(other)
    no_parent = tmp_path / "no_parent.urdf"
    no_parent.write_text('<robot name="x"><link name="a"/><joint name="j" type="fixed"><child link="a"/></joint>'
                         "</robot>")
    with pytest.raises(ValueError, match=r"^no_parent\.urdf: cannot parse URDF: ") as info:
        load_chain(no_parent)
    assert "\n" not in str(info.value)


def test_example_robot_urdf_names_and_its_errors(monkeypatch):
    with pytest.raises(ValueError, match=r"^example robot 'ur55': unknown, expected one of \['panda', 'ur5'\]"):
        example_robot_urdf("ur55")

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    with pytest.raises(ValueError) as info:
        example_robot_urdf("ur5")
    assert str(info.value) == ("example robot 'ur5': example-robot-data is not installed "
                               "(pip install -e '.[robots]')")


@needs_example_robots
def test_example_robot_urdf_finds_the_wheel_files():
    ur5, panda = example_robot_urdf("ur5"), example_robot_urdf("panda")
    assert ur5.is_file() and ur5.as_posix().endswith("robots/ur_description/urdf/ur5_robot.urdf")
    assert panda.is_file() and panda.as_posix().endswith("robots/panda_description/urdf/panda.urdf")
    with pytest.raises(ValueError, match=r"is not in the installed example-robot-data"):
        example_robot_urdf("ur_description/urdf/nothing.urdf")
