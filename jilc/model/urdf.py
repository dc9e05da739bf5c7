"""Revolute chains from URDF files (docs/model.md#urdf-chains-frame-conventions).

A URDF describes a tree of links joined by joints; :func:`load_chain` takes the path
from a base link to a tip link and turns it into a :class:`~jilc.model.robot.Robot`:
one joint per revolute (or continuous) joint on the path, every fixed joint merged
into its parent link, all vectors and inertias expressed in the base link's
orientation at q = 0 (jilc's convention: every link frame coincides in orientation
with the base frame at q = 0). The URDF is read by ``yourdfpy``; this module only
composes the parsed joint origins and inertials.

Everything that is not a chain of revolute joints gets a ``ValueError`` of one line
that names the joint or link: a prismatic, floating or planar joint, or a mimic
joint, on the path; a revolute or continuous joint without an ``<axis>``; a branch
that moves between base and tip; a closed loop; a moving link without mass; a base
or tip that is not in the file.
"""

from __future__ import annotations

import importlib.metadata
import pathlib
from typing import NamedTuple, Sequence

import numpy as np

from .robot import Robot, validate_robot

__all__ = ["UrdfChain", "load_chain", "robot_from_urdf", "write_urdf", "example_robot_urdf",
           "EXAMPLE_ROBOTS", "PAPER_ARM_URDF"]

# The robots of example-robot-data that :func:`example_robot_urdf` knows by name
# (files below its share/example-robot-data/robots/).
EXAMPLE_ROBOTS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}

# The paper's arm (jilc.paper_robot() with its default radius) as a URDF, written by
# write_urdf(paper_robot(), PAPER_ARM_URDF).
PAPER_ARM_URDF = pathlib.Path(__file__).with_name("robots") / "paper_arm.urdf"

_REVOLUTE = ("revolute", "continuous")


class UrdfChain(NamedTuple):
    """A revolute chain read from a URDF.

    ``robot`` is the chain; ``joints`` the names of its n revolute joints, base to
    tip; ``links`` the n URDF links they move (joint i's child link, into which the
    links fixed to it are merged); ``lower``/``upper`` the joints' position limits
    [rad], (n,), or None when some joint of the chain has none (a continuous joint,
    or a revolute one without both ``lower`` and ``upper``); ``effort`` the joints'
    torque limits [N m] (the ``<limit effort>``), (n,), or None when some joint has
    no positive one.
    """

    robot: Robot
    joints: tuple
    links: tuple
    lower: np.ndarray | None
    upper: np.ndarray | None
    effort: np.ndarray | None = None


def _fail(path: pathlib.Path, message: str):
    raise ValueError(f"{path.name}: {message}")


def _origin(element) -> np.ndarray:
    """The 4x4 transform of a parsed ``<origin>`` (identity when it is absent)."""
    return np.eye(4) if element.origin is None else np.asarray(element.origin, dtype=np.float64)


def _parse(path: pathlib.Path):
    """The parsed URDF and the names of the joints that have an ``<axis>`` element.

    yourdfpy fills in the URDF default axis (1, 0, 0) for a joint without ``<axis>``,
    so the parsed joint cannot tell an explicit (1, 0, 0) from a missing axis; one
    XPath query on the same file (lxml, the parser yourdfpy itself uses) does.
    """
    import yourdfpy
    from lxml import etree

    if not path.is_file():
        raise ValueError(f"urdf: no such file: {path}")
    try:
        root = etree.parse(str(path)).getroot()
    except etree.XMLSyntaxError as e:
        _fail(path, f"not well-formed XML: {' '.join(str(e).split())}")
    if root.tag != "robot":
        _fail(path, f"the root element is <{root.tag}>, not <robot>")
    with_axis = set(root.xpath("joint[axis]/@name"))
    try:
        urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as e:  # the parser's own errors (a joint without <parent>, ...), one line
        _fail(path, f"cannot parse URDF: {type(e).__name__}: {' '.join(str(e).split())}")
    return urdf.robot, with_axis


class _Tree:
    """Parent and children maps of a URDF's links, checked to form a tree."""

    def __init__(self, path, robot):
        self.path = path
        self.links = {link.name: link for link in robot.links}
        self.parent = {}  # link -> the joint whose child it is
        self.children = {name: [] for name in self.links}  # link -> joints whose parent it is
        for joint in robot.joints:
            for role, name in (("parent", joint.parent), ("child", joint.child)):
                if name not in self.links:
                    _fail(path, f"joint {joint.name}: its {role} link {name!r} is not defined")
            if joint.child in self.parent:
                _fail(path, f"closed loop: link {joint.child} is the child of joints "
                      f"{self.parent[joint.child].name} and {joint.name} (a URDF must be a tree)")
            self.parent[joint.child] = joint
            self.children[joint.parent].append(joint)

    def root(self) -> str:
        roots = [name for name in self.links if name not in self.parent]
        if not roots:
            _fail(self.path, "closed loop: every link is a joint's child, so there is no root link")
        if len(roots) > 1:
            _fail(self.path, f"several root links ({', '.join(roots)}): give base=")
        return roots[0]

    def check_link(self, name, role):
        if name not in self.links:
            _fail(self.path, f"{role} link {name!r} is not in the URDF")

    def moves(self, link, seen=None) -> bool:
        """Whether a joint other than a fixed one is below ``link``."""
        seen = set() if seen is None else seen
        if link in seen:
            _fail(self.path, f"closed loop through link {link}")
        seen.add(link)
        return any(j.type != "fixed" or self.moves(j.child, seen) for j in self.children[link])

    def default_tip(self, base) -> str:
        """Down from ``base`` along the one child that leads to moving joints; where none
        does, on along single children; an error where two children lead to moving joints."""
        link = base
        while True:
            moving = [j for j in self.children[link] if j.type != "fixed" or self.moves(j.child)]
            if len(moving) > 1:
                _fail(self.path, f"link {link} branches into joints "
                      f"{', '.join(j.name for j in moving)} that move: give the chain's tip=")
            if not moving:
                break
            link = moving[0].child
        while len(self.children[link]) == 1:
            link = self.children[link][0].child
        return link

    def path_joints(self, base, tip) -> list:
        """The joints from ``base`` down to ``tip``."""
        joints, link, seen = [], tip, set()
        while link != base:
            if link in seen:
                _fail(self.path, f"closed loop through link {link}")
            seen.add(link)
            if link not in self.parent:
                _fail(self.path, f"tip link {tip} is not below base link {base}")
            joints.append(self.parent[link])
            link = self.parent[link].parent
        return joints[::-1]

    def rigid_members(self, link, stop, locked):
        """(link, transform from ``link``'s frame) of every link that moves with ``link``.

        Children through fixed joints belong to it; ``stop`` (the chain's next joint)
        ends the search; with ``locked`` every other joint below counts as fixed at its
        zero position, without it such a joint is a branch and an error.
        """
        out, todo, seen = [], [(link, np.eye(4))], set()
        while todo:
            name, T = todo.pop()
            if name in seen:
                _fail(self.path, f"closed loop through link {name}")
            seen.add(name)
            out.append((name, T))
            for j in self.children[name]:
                if j is stop:
                    continue
                if j.type != "fixed" and not locked:
                    _fail(self.path, f"link {name} branches off the chain at joint {j.name} ({j.type}) "
                          "between base and tip; only fixed joints may branch off a link that a later "
                          "joint of the chain moves")
                todo.append((j.child, T @ _origin(j)))
        return out


def _inertial(path, link):
    """(mass, COM, inertia about the COM), both in the link's frame; None when massless."""
    inertial = link.inertial
    if inertial is None:
        return None
    if inertial.mass is None:
        _fail(path, f"link {link.name}: <inertial> has no <mass>")
    mass = float(inertial.mass)
    if not np.isfinite(mass) or mass < 0:
        _fail(path, f"link {link.name}: mass must be finite and >= 0, got {mass}")
    if mass == 0:
        return None
    T = _origin(inertial)
    I = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, dtype=np.float64)
    R = T[:3, :3]
    return mass, T[:3, 3].copy(), R @ I @ R.T


def _merge(parts):
    """(mass, COM, inertia about the COM) of rigidly joined bodies (parallel-axis theorem)."""
    if len(parts) == 1:
        return parts[0]
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        d = c - com
        inertia = inertia + I + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def _number(path, joint, value) -> float:
    """A ``<dynamics>`` attribute (yourdfpy keeps them as strings), 0 when absent."""
    try:
        return 0.0 if value is None else float(value)
    except ValueError:
        _fail(path, f"joint {joint.name}: <dynamics> value {value!r} is not a number")


def load_chain(path, base: str | None = None, tip: str | None = None,
               gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> UrdfChain:
    """The revolute chain from ``base`` to ``tip`` of a URDF (docs/model.md#urdf-chains-frame-conventions).

    Args:
      path: the URDF file.
      base: the link fixed to the world; default the URDF's root link.
      tip: the chain's last link; default, from the base down, the one child that
        leads to moving joints as long as there is one, then on along single children
        (the leaf of a chain); two children that lead to moving joints are an error
        naming the link.
      gravity: (3,) gravity in the base link's frame [m/s^2].

    Returns:
      :class:`UrdfChain`. Each revolute or continuous joint on the path is a joint of
      the chain; links fixed to a moving link are merged into it; everything below
      the chain's last joint moves with it (its joints, e.g. a gripper's fingers,
      locked at their zero position); the part above the first joint is the base.
      Joint damping and friction (``<dynamics>``) become ``viscous`` and ``coulomb``.

    Raises:
      ValueError: one line naming the joint or link of a structure jilc does not model.
    """
    path = pathlib.Path(path)
    gravity = np.asarray(gravity, dtype=np.float64)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise ValueError(f"gravity: expected 3 finite numbers, got {gravity.tolist()}")
    parsed, with_axis = _parse(path)
    tree = _Tree(path, parsed)
    if base is None:
        base = tree.root()
    tree.check_link(base, "base")
    if tip is None:
        tip = tree.default_tip(base)
    tree.check_link(tip, "tip")
    path_joints = tree.path_joints(base, tip)
    for j in path_joints:
        if j.type not in _REVOLUTE + ("fixed",):
            _fail(path, f"joint {j.name} is {j.type}: only revolute, continuous and fixed joints can be "
                  "in the chain")
        if j.type in _REVOLUTE:
            if j.mimic is not None:
                _fail(path, f"joint {j.name} mimics joint {j.mimic.joint}: coupled joints are not supported")
            if j.name not in with_axis:
                _fail(path, f"joint {j.name} ({j.type}) has no <axis>: give it explicitly "
                      "(the URDF default (1, 0, 0) is not assumed)")
    chain = [k for k, j in enumerate(path_joints) if j.type in _REVOLUTE]
    if not chain:
        _fail(path, f"no revolute or continuous joint between base {base} and tip {tip}")
    n = len(chain)

    def transform(a, b):
        """Transform from the child frame of path joint a (-1: the base link) to that of path joint b."""
        T = np.eye(4)
        for j in path_joints[a + 1:b + 1]:
            T = T @ _origin(j)
        return T

    # R: orientation of the current joint's frame (its child link's frame) in the base frame.
    R = np.eye(3)
    prev = -1  # index into path_joints of the previous chain joint (-1: the base link)
    axes, links, masses, coms, inertias = [], [], [], [], []
    viscous, coulomb, lower, upper, effort = [], [], [], [], []
    for i, k in enumerate(chain):
        joint = path_joints[k]
        T = transform(prev, k)
        if i > 0:
            links.append(R @ T[:3, 3])  # joint i-1 -> joint i, in base coordinates
        R = R @ T[:3, :3]
        axis = np.asarray(joint.axis, dtype=np.float64)
        norm = float(np.linalg.norm(axis))
        if not (np.isfinite(norm) and norm > 1e-12):
            _fail(path, f"joint {joint.name}: the axis {axis.tolist()} is not a direction")
        axes.append(R @ (axis if norm == 1.0 else axis / norm))
        last = i == n - 1
        stop = None if last else path_joints[chain[i + 1]]
        members = tree.rigid_members(joint.child, stop, locked=last)
        parts = []
        for name, T_link in members:
            part = _inertial(path, tree.links[name])
            if part is not None:
                m, c, I = part
                Rl = T_link[:3, :3]
                parts.append((m, T_link[:3, 3] + Rl @ c, Rl @ I @ Rl.T))
        if not parts:
            _fail(path, f"link {joint.child} (moved by joint {joint.name}) has no mass: no <inertial> with "
                  "mass > 0 on it or on a link fixed to it")
        m, c, I = _merge(parts)
        eig = np.linalg.eigvalsh(0.5 * (I + I.T))
        if not eig.min() > 0:
            _fail(path, f"link {joint.child} (moved by joint {joint.name}): its inertia about the centre of "
                  f"mass is not positive definite (eigenvalues {eig.tolist()})")
        masses.append(m)
        coms.append(R @ c)
        inertias.append(R @ I @ R.T)
        dyn = joint.dynamics
        friction = [_number(path, joint, getattr(dyn, key, None)) for key in ("damping", "friction")]
        if not all(np.isfinite(f) and f >= 0 for f in friction):
            _fail(path, f"joint {joint.name}: <dynamics> damping and friction must be >= 0")
        viscous.append(friction[0])
        coulomb.append(friction[1])
        lim = joint.limit
        effort.append(float(lim.effort) if lim is not None and lim.effort is not None and lim.effort > 0 else None)
        if joint.type == "revolute" and lim is not None and lim.lower is not None and lim.upper is not None:
            lo, hi = float(lim.lower), float(lim.upper)
            if not lo < hi:
                _fail(path, f"joint {joint.name}: limit lower {lo} is not below upper {hi}")
            lower.append(lo)
            upper.append(hi)
        else:
            lower.append(None)
            upper.append(None)
        prev = k
    # joint n -> the tip link's origin (no part of the dynamics)
    links.append(R @ transform(prev, len(path_joints) - 1)[:3, 3])
    robot = Robot(
        axes=np.asarray(axes), links=np.asarray(links), masses=np.asarray(masses), coms=np.asarray(coms),
        inertias=np.asarray(inertias), gravity=gravity,
        viscous=np.asarray(viscous), coulomb=np.asarray(coulomb),
    )
    validate_robot(robot, name=f"{path.name} robot")
    limited = all(lo is not None for lo in lower)
    return UrdfChain(
        robot=robot,
        joints=tuple(path_joints[k].name for k in chain),
        links=tuple(path_joints[k].child for k in chain),
        lower=np.asarray(lower, dtype=np.float64) if limited else None,
        upper=np.asarray(upper, dtype=np.float64) if limited else None,
        effort=np.asarray(effort, dtype=np.float64) if all(e is not None for e in effort) else None,
    )


def robot_from_urdf(path, base: str | None = None, tip: str | None = None,
                    gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> Robot:
    """The :class:`Robot` of :func:`load_chain` (the chain from ``base`` to ``tip``).

    Args:
      path: the URDF file.
      base: the link fixed to the world; default the URDF's root link.
      tip: the chain's last link; default the end of the one chain.
      gravity: (3,) gravity in the base link's frame [m/s^2].

    Returns:
      The chain's :class:`Robot`.
    """
    return load_chain(path, base=base, tip=tip, gravity=gravity).robot


def write_urdf(robot: Robot, path, lower=None, upper=None, name: str = "jilc_robot") -> pathlib.Path:
    """Write one (unbatched) :class:`Robot` as a URDF that :func:`load_chain` reads back.

    Links ``base_link``, ``link1`` .. ``linkn`` and ``tip`` (a frame at the end of
    link n); joints ``joint1`` .. ``jointn`` (continuous, or revolute with the limits
    ``lower``/``upper`` (n,) when given) and the fixed ``tip_joint``. Joint i sits at
    links[i-1] from joint i-1 with no rotation (joint 1 at the base origin), so every
    link frame has the base orientation at q = 0, as in jilc. Gravity is not part of
    a URDF.
    """
    import yourdfpy as y

    n = robot.n
    arr = {f: np.asarray(getattr(robot, f), dtype=np.float64) for f in Robot._fields}
    if arr["masses"].ndim != 1:
        raise ValueError("write_urdf: one robot, not a batch")
    if (lower is None) != (upper is None):
        raise ValueError("write_urdf: give both lower and upper, or neither")

    def origin(xyz):
        T = np.eye(4)
        T[:3, 3] = xyz
        return T

    links = [y.Link(name="base_link")]
    joints = []
    for i in range(n):
        links.append(y.Link(name=f"link{i + 1}", inertial=y.Inertial(
            origin=origin(arr["coms"][i]), mass=float(arr["masses"][i]), inertia=arr["inertias"][i])))
        dynamics = None
        if arr["viscous"][i] != 0 or arr["coulomb"][i] != 0:
            dynamics = y.Dynamics(damping=float(arr["viscous"][i]), friction=float(arr["coulomb"][i]))
        limit = None
        if lower is not None:
            limit = y.Limit(effort=0.0, velocity=0.0, lower=float(lower[i]), upper=float(upper[i]))
        joints.append(y.Joint(
            name=f"joint{i + 1}", type="continuous" if limit is None else "revolute",
            parent="base_link" if i == 0 else f"link{i}", child=f"link{i + 1}",
            origin=origin(np.zeros(3) if i == 0 else arr["links"][i - 1]), axis=arr["axes"][i],
            dynamics=dynamics, limit=limit))
    links.append(y.Link(name="tip"))
    joints.append(y.Joint(name="tip_joint", type="fixed", parent=f"link{n}", child="tip",
                          origin=origin(arr["links"][n - 1])))
    urdf = y.URDF(robot=y.Robot(name=name, links=links, joints=joints), build_scene_graph=False,
                  load_meshes=False)
    path = pathlib.Path(path)
    urdf.write_xml_file(str(path))
    return path


def example_robot_urdf(name: str) -> pathlib.Path:
    """The URDF file of a robot of the installed ``example-robot-data`` wheel.

    ``name``: one of :data:`EXAMPLE_ROBOTS` ('ur5', 'panda'), or a path below the
    wheel's ``share/example-robot-data/robots/`` folder
    (e.g. 'ur_description/urdf/ur10_robot.urdf').
    """
    relative = EXAMPLE_ROBOTS.get(name, name)
    if "/" not in relative:
        raise ValueError(f"example robot {name!r}: unknown, expected one of {sorted(EXAMPLE_ROBOTS)} "
                         "or a path below example-robot-data's robots/ folder")
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ValueError(f"example robot {name!r}: example-robot-data is not installed "
                         "(pip install -e '.[robots]')") from None
    suffix = "share/example-robot-data/robots/" + relative
    for file in dist.files or ():
        if str(file).replace("\\", "/").endswith(suffix):
            found = pathlib.Path(dist.locate_file(file))
            if found.is_file():
                return found
    fallback = pathlib.Path(dist.locate_file("cmeel.prefix/" + suffix))
    if fallback.is_file():
        return fallback
    raise ValueError(f"example robot {name!r}: {relative} is not in the installed example-robot-data "
                     f"{dist.version} (pip install -e '.[robots]')")
